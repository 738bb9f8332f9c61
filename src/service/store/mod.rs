//! The durable study queue: SQLite (embedded default) or PostgreSQL (shared by many nodes).
//!
//! One `Store` type over either backend, chosen by the database URL. The SQL is written once
//! (`$n` placeholders, which both engines accept) and each method's body is compiled for
//! both pools by the `writer!`/`reader!` macros; the only dialect switch is the claim's
//! `FOR UPDATE SKIP LOCKED` on PostgreSQL. Timestamps shown to users are RFC 3339 text;
//! lease deadlines are Unix milliseconds of the node that writes them.
//!
//! SQLite: WAL journal, `synchronous = NORMAL`, a busy timeout, and every write through a
//! pool of exactly one connection, so writes are serialized in-process and "database is
//! locked" cannot reach a client; reads go through a separate pool and never block the
//! writer. A writer connection whose transaction state is in doubt after a failed write
//! (disk full, I/O error) is closed and replaced, never reused. PostgreSQL: one pool;
//! concurrent claims by many nodes skip each other's locked rows.
//!
//! Errors are classified ([`StoreError::is_transient`]): a fault of the storage or the
//! connection (I/O, disk full, read-only, locked, connection lost) is worth retrying and
//! is answered 503; anything else is a defect or corruption (500, logged with its cause).

mod chunks;
mod nodes;
mod retention;

pub use chunks::{BatchState, ChunkInfo, ChunkOutcome, ChunkRow, ChunkStatus, NewChunk};
pub use nodes::{NodeInfo, NodeRow, NodeState};
pub use retention::Retained;

use std::collections::HashMap;
use std::str::FromStr;
use std::time::Duration;

use chrono::{SecondsFormat, Utc};
use serde::{Deserialize, Serialize};
use sqlx::postgres::{PgConnectOptions, PgPoolOptions};
use sqlx::sqlite::{
    SqliteAutoVacuum, SqliteConnectOptions, SqliteJournalMode, SqlitePoolOptions, SqliteSynchronous,
};
use sqlx::Connection as _;
use sqlx::{FromRow, PgPool, SqlitePool};
use uuid::Uuid;

/// Lifecycle state of a study. Its names (`as_str`, `Display`, `FromStr`, the list of
/// all of them) come from `strum`, in the lowercase spelling serde also uses.
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    Hash,
    Serialize,
    Deserialize,
    strum::IntoStaticStr,
    strum::Display,
    strum::EnumString,
    strum::VariantArray,
)]
#[serde(rename_all = "lowercase")]
#[strum(
    serialize_all = "lowercase",
    parse_err_ty = String,
    parse_err_fn = unknown_status
)]
pub enum Status {
    Queued,
    Running,
    Succeeded,
    Failed,
    Cancelled,
}

fn unknown_status(s: &str) -> String {
    let all: Vec<&str> = Status::ALL.iter().map(|s| s.as_str()).collect();
    format!("unknown status `{s}`; one of {}", all.join(", "))
}

impl Status {
    /// Every status, in lifecycle order.
    pub const ALL: &'static [Status] = <Status as strum::VariantArray>::VARIANTS;

    pub fn as_str(self) -> &'static str {
        self.into()
    }

    pub fn is_terminal(self) -> bool {
        matches!(self, Status::Succeeded | Status::Failed | Status::Cancelled)
    }
}

/// Errors of the store.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    #[error("database error: {0}")]
    Db(#[from] sqlx::Error),
    #[error("migration failed: {0}")]
    Migrate(#[from] sqlx::migrate::MigrateError),
    #[error("corrupt row: {0}")]
    Corrupt(String),
    /// The claim is no longer the caller's (taken over after its lease expired, ended,
    /// or deleted): nothing was written.
    #[error("no longer ours: {0}")]
    Fenced(String),
}

impl StoreError {
    /// A fault of the storage or of the connection to it rather than of the data: the
    /// same call may succeed later (the disk has room again, the server is back). Disk
    /// full, I/O errors, a read-only file system, a locked or busy database, a lost or
    /// refused connection, a pool with no connection to give; PostgreSQL's connection
    /// exceptions, operator intervention (shutdown, restart), insufficient resources,
    /// serialization failures and deadlocks.
    pub fn is_transient(&self) -> bool {
        match self {
            StoreError::Db(e) => db_error_is_transient(e),
            StoreError::Migrate(sqlx::migrate::MigrateError::Execute(e)) => {
                db_error_is_transient(e)
            }
            _ => false,
        }
    }
}

/// See [`StoreError::is_transient`].
fn db_error_is_transient(e: &sqlx::Error) -> bool {
    match e {
        sqlx::Error::Io(_)
        | sqlx::Error::PoolTimedOut
        | sqlx::Error::PoolClosed
        | sqlx::Error::WorkerCrashed
        | sqlx::Error::Tls(_)
        | sqlx::Error::Protocol(_) => true,
        sqlx::Error::Database(d) => {
            if let Some(s) = d.try_downcast_ref::<sqlx::sqlite::SqliteError>() {
                let code = sqlx::error::DatabaseError::code(s)
                    .and_then(|c| c.parse::<i32>().ok())
                    .unwrap_or_default();
                sqlite_code_is_transient(code)
            } else {
                d.code().is_some_and(|c| pg_code_is_transient(&c))
            }
        }
        _ => false,
    }
}

/// SQLite result codes (primary code = the low byte of the extended one): BUSY 5,
/// LOCKED 6, NOMEM 7, READONLY 8, IOERR 10, FULL 13, CANTOPEN 14, PROTOCOL 15.
fn sqlite_code_is_transient(extended: i32) -> bool {
    matches!(extended & 0xff, 5 | 6 | 7 | 8 | 10 | 13 | 14 | 15)
}

/// PostgreSQL SQLSTATEs: class 08 (connection exception), 53 (insufficient resources:
/// disk full, out of memory, too many connections), 57P (operator intervention:
/// shutdown, crash, cannot connect now), 58 (system error: I/O), serialization failure,
/// deadlock, lock not available, read-only transaction (a standby).
fn pg_code_is_transient(code: &str) -> bool {
    code.starts_with("08")
        || code.starts_with("53")
        || code.starts_with("57P")
        || code.starts_with("58")
        || matches!(code, "40001" | "40P01" | "55P03" | "25006")
}

/// The fencing token of claimed work: the claiming node and the attempt number its
/// claim counted. Every write of claimed work requires both, so neither another node
/// nor an older claim of the same node (its lease expired and the work was claimed
/// again) can write over the current claim.
#[derive(Debug, Clone, Copy)]
pub struct Claim<'a> {
    pub node: &'a str,
    pub attempt: i64,
}

/// One row of `studies`.
#[derive(Debug, Clone, FromRow)]
pub struct StudyRow {
    pub seq: i64,
    pub id: String,
    pub kind: String,
    pub status: String,
    pub spec: String,
    pub idempotency_key: Option<String>,
    pub progress_done: i64,
    pub progress_total: i64,
    pub attempts: i64,
    pub error: Option<String>,
    pub cancel_requested: bool,
    pub created_at: String,
    pub started_at: Option<String>,
    pub finished_at: Option<String>,
    /// The node coordinating the study while it runs (kept afterwards: the last one).
    pub node_id: Option<String>,
    pub lease_expires_ms: Option<i64>,
    /// The quick lane may coordinate the study and run its chunks.
    pub quick: bool,
    /// Bytes the study keeps in the database (spec, result, chunk tasks).
    pub stored_bytes: i64,
}

impl StudyRow {
    pub fn status(&self) -> Result<Status, StoreError> {
        self.status.parse().map_err(StoreError::Corrupt)
    }
}

/// A validated submission.
#[derive(Debug, Clone)]
pub struct NewStudy {
    pub kind: String,
    pub spec: serde_json::Value,
    pub total: u64,
    pub idempotency_key: Option<String>,
    /// Small enough for the quick lane (see [`QUICK_MAX_SIMULATIONS`]).
    pub quick: bool,
}

/// Studies of at most this many simulations (and their chunks) may run on a node's quick
/// lane; one whose run there outlasts the lane's budget is moved to the normal lane.
pub const QUICK_MAX_SIMULATIONS: u64 = 64;

/// Which claims a coordinator or compute slot makes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Lane {
    /// Any work, oldest (studies) or smallest virtual time (chunks) first.
    Normal,
    /// Only work marked quick.
    Quick,
}

impl Lane {
    fn filter(self) -> &'static str {
        match self {
            Lane::Normal => "TRUE",
            Lane::Quick => "quick = TRUE",
        }
    }
}

/// What `insert` did.
#[derive(Debug)]
pub enum Inserted {
    Created(StudyRow),
    /// A study with this idempotency key exists already.
    Existing(StudyRow),
    /// The queue holds `queue_limit` studies already.
    QueueFull,
}

/// How a run ended.
#[derive(Debug, Clone, PartialEq)]
pub enum Outcome {
    Succeeded { result: String },
    Failed { error: String },
    Cancelled,
}

/// Filters of the list endpoint.
#[derive(Debug, Clone, Default)]
pub struct ListFilter {
    pub status: Option<Status>,
    pub kind: Option<String>,
    /// Only rows with `seq` below this (the cursor of the previous page).
    pub before_seq: Option<i64>,
    pub limit: i64,
}

/// Progress write-back result: whether the study should stop.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Liveness {
    Continue,
    /// Cancel was requested, or the row is gone (deleted).
    Stop,
}

pub fn now() -> String {
    Utc::now().to_rfc3339_opts(SecondsFormat::Millis, true)
}

/// Wall clock in Unix milliseconds (lease deadlines, heartbeats).
pub fn now_ms() -> i64 {
    Utc::now().timestamp_millis()
}

/// `i64` of a count (saturating; counts never come near the limit).
pub(crate) fn int(n: u64) -> i64 {
    i64::try_from(n).unwrap_or(i64::MAX)
}

const COLUMNS: &str = "seq, id, kind, status, spec, idempotency_key, progress_done, \
     progress_total, attempts, error, cancel_requested, created_at, started_at, finished_at, \
     node_id, lease_expires_ms, quick, stored_bytes";

/// [`COLUMNS`] without the spec body (the list endpoint never reads it).
const LIST_COLUMNS: &str = "seq, id, kind, status, '' AS spec, idempotency_key, progress_done, \
     progress_total, attempts, error, cancel_requested, created_at, started_at, finished_at, \
     node_id, lease_expires_ms, quick, stored_bytes";

/// The database engine behind a [`Store`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Backend {
    Sqlite,
    Postgres,
}

impl Backend {
    /// The engine a `--db` value names: `postgres://` / `postgresql://` URLs are
    /// PostgreSQL, anything else (a path or a `sqlite:` URL) is SQLite.
    pub fn of(db: &str) -> Self {
        if db.starts_with("postgres://") || db.starts_with("postgresql://") {
            Backend::Postgres
        } else {
            Backend::Sqlite
        }
    }

    pub fn as_str(self) -> &'static str {
        match self {
            Backend::Sqlite => "sqlite",
            Backend::Postgres => "postgres",
        }
    }

    /// Row lock held for the rest of a transaction (PostgreSQL); SQLite has one writer,
    /// so its transactions cannot interleave.
    fn row_lock(self) -> &'static str {
        match self {
            Backend::Sqlite => "",
            Backend::Postgres => " FOR UPDATE",
        }
    }

    /// Row lock of a claim: concurrent claimers on PostgreSQL skip rows another
    /// transaction holds; SQLite has one writer, so its claims cannot interleave.
    fn claim_lock(self) -> &'static str {
        match self {
            Backend::Sqlite => "",
            Backend::Postgres => " FOR UPDATE SKIP LOCKED",
        }
    }
}

#[derive(Debug, Clone)]
enum Pools {
    Sqlite {
        writer: SqlitePool,
        reader: SqlitePool,
    },
    Postgres(PgPool),
}

/// Bind `$db` to the pool for writes and evaluate `$body` (compiled once per backend).
macro_rules! writer {
    ($store:expr, |$db:ident| $body:expr) => {
        match &$store.pools {
            $crate::service::store::Pools::Sqlite { writer, .. } => {
                let $db = writer;
                $body
            }
            $crate::service::store::Pools::Postgres(pool) => {
                let $db = pool;
                $body
            }
        }
    };
}

/// Bind `$db` to the pool for reads and evaluate `$body` (compiled once per backend).
macro_rules! reader {
    ($store:expr, |$db:ident| $body:expr) => {
        match &$store.pools {
            $crate::service::store::Pools::Sqlite { reader, .. } => {
                let $db = reader;
                $body
            }
            $crate::service::store::Pools::Postgres(pool) => {
                let $db = pool;
                $body
            }
        }
    };
}

pub(crate) use {reader, writer};

/// PostgreSQL notification channels: nodes LISTEN so idle ones wake at once instead of
/// at their next poll.
pub mod channel {
    /// A study became claimable (submitted, or put back).
    pub const STUDIES: &str = "rockstudy_studies";
    /// Chunks became claimable (planned, or put back).
    pub const CHUNKS: &str = "rockstudy_chunks";
    /// A chunk finished (its coordinator may go on).
    pub const CHUNK_DONE: &str = "rockstudy_chunk_done";
    pub const ALL: [&str; 3] = [STUDIES, CHUNKS, CHUNK_DONE];
}

/// Handle on the database.
#[derive(Debug, Clone)]
pub struct Store {
    pools: Pools,
    /// PostgreSQL: the URL, for the listener's own connection.
    url: Option<String>,
}

/// The PostgreSQL advisory lock key that serializes submissions (the queue limit).
const SUBMIT_LOCK: i64 = 0x726f_636b_7375_626d; // "rocksubm"

/// Ending a study ends its chunks: waiting ones are cancelled, leases dropped, stored
/// outputs dropped (the result holds them). `$1` = now, `$2` = study id.
pub(crate) const END_CHUNKS: &str = "UPDATE chunks SET \
         status = CASE WHEN status IN ('queued', 'running') THEN 'cancelled' ELSE status END, \
         finished_at = CASE WHEN status IN ('queued', 'running') THEN $1 ELSE finished_at END, \
         lease_expires_ms = NULL, output = NULL \
     WHERE study_id = $2";

impl Store {
    /// Open and migrate the database `db`: a SQLite file path or `sqlite:` URL (created if
    /// needed), or a `postgres://` URL (the database must exist).
    pub async fn connect(db: &str) -> Result<Self, StoreError> {
        Self::connect_sized(db, 8).await
    }

    /// Like [`Store::connect`], with at most `connections` PostgreSQL connections (a
    /// node sizes it from its coordinators and compute slots; SQLite ignores it).
    pub async fn connect_sized(db: &str, connections: u32) -> Result<Self, StoreError> {
        match Backend::of(db) {
            Backend::Sqlite => Self::connect_sqlite(db).await,
            Backend::Postgres => Self::connect_postgres(db, connections.max(2)).await,
        }
    }

    async fn connect_sqlite(db: &str) -> Result<Self, StoreError> {
        let options = if db.starts_with("sqlite:") {
            SqliteConnectOptions::from_str(db)?
        } else {
            SqliteConnectOptions::new().filename(db)
        };
        let options = options
            .create_if_missing(true)
            .journal_mode(SqliteJournalMode::Wal)
            .synchronous(SqliteSynchronous::Normal)
            .busy_timeout(Duration::from_secs(10))
            .foreign_keys(true);
        let writer = SqlitePoolOptions::new()
            .max_connections(1)
            .min_connections(1)
            .acquire_timeout(Duration::from_secs(10))
            // A failed COMMIT or ROLLBACK (disk full, I/O error, read-only file system)
            // can leave sqlx's count of open transactions out of step with SQLite's: the
            // next BEGIN would then open a SAVEPOINT inside a transaction nobody commits,
            // and every later write would be acknowledged and silently lost. A connection
            // still in a transaction when it comes back to the pool is closed (the pool
            // opens a fresh one). The ping orders this check after the rollback a dropped
            // transaction queued.
            .after_release(|conn, _meta| {
                Box::pin(async move {
                    conn.ping().await?;
                    let clean = !sqlx::Connection::is_in_transaction(conn);
                    if !clean {
                        tracing::warn!(
                            "closing a database connection left inside a failed transaction"
                        );
                    }
                    Ok(clean)
                })
            })
            // New files free pages as retention deletes (`incremental_vacuum`); on older
            // files the setting only takes effect after a manual VACUUM, and freed pages
            // are reused instead. Set by the writer only: on a reader connection the
            // pragma would contend for the write lock.
            .connect_with(options.clone().auto_vacuum(SqliteAutoVacuum::Incremental))
            .await?;
        sqlx::migrate!("./migrations/sqlite").run(&writer).await?;
        let reader = SqlitePoolOptions::new()
            .max_connections(4)
            .acquire_timeout(Duration::from_secs(10))
            .connect_with(options)
            .await?;
        Ok(Self {
            pools: Pools::Sqlite { writer, reader },
            url: None,
        })
    }

    async fn connect_postgres(db: &str, connections: u32) -> Result<Self, StoreError> {
        let options = PgConnectOptions::from_str(db)?;
        // A short acquire timeout: while the server is away, a request fails (503) in
        // seconds rather than hanging; background work retries with back-off.
        let pool = PgPoolOptions::new()
            .max_connections(connections)
            .acquire_timeout(Duration::from_secs(5))
            .connect_with(options)
            .await?;
        // Migrations take an advisory lock: nodes starting together migrate once.
        sqlx::migrate!("./migrations/postgres").run(&pool).await?;
        Ok(Self {
            pools: Pools::Postgres(pool),
            url: Some(db.to_string()),
        })
    }

    /// Tell listening nodes about new work on `channel` (PostgreSQL; SQLite has one
    /// process, which notifies in memory). Best effort: polling is the backstop.
    pub(crate) async fn notify(&self, channel: &str) {
        if let Pools::Postgres(pool) = &self.pools {
            if let Err(e) = sqlx::query("SELECT pg_notify($1, '')")
                .bind(channel)
                .execute(pool)
                .await
            {
                tracing::debug!(error = %e, channel, "cannot notify");
            }
        }
    }

    /// A listener on every channel of [`channel`] (PostgreSQL only).
    pub async fn listener(&self) -> Result<Option<sqlx::postgres::PgListener>, StoreError> {
        match (&self.pools, &self.url) {
            // Its own connection: a listener holds one for good, not one of the pool's.
            (Pools::Postgres(_), Some(url)) => {
                let mut l = sqlx::postgres::PgListener::connect(url).await?;
                l.listen_all(channel::ALL).await?;
                Ok(Some(l))
            }
            _ => Ok(None),
        }
    }

    pub fn backend(&self) -> Backend {
        match self.pools {
            Pools::Sqlite { .. } => Backend::Sqlite,
            Pools::Postgres(_) => Backend::Postgres,
        }
    }

    pub async fn close(&self) {
        match &self.pools {
            Pools::Sqlite { writer, reader } => {
                reader.close().await;
                writer.close().await;
            }
            Pools::Postgres(pool) => pool.close().await,
        }
    }

    /// The database answers (both pools on SQLite).
    pub async fn ping(&self) -> Result<(), StoreError> {
        reader!(self, |db| sqlx::query("SELECT 1")
            .execute(db)
            .await?
            .rows_affected());
        writer!(self, |db| sqlx::query("SELECT 1")
            .execute(db)
            .await?
            .rows_affected());
        Ok(())
    }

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
                 quick, stored_bytes) \
             SELECT $1, $2, 'queued', $3, $4, $5, $6, $7, $8 \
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
    pub async fn list(&self, f: &ListFilter) -> Result<Vec<StudyRow>, StoreError> {
        let q = format!(
            "SELECT {LIST_COLUMNS} FROM studies \
             WHERE ($1 IS NULL OR status = $1) AND ($2 IS NULL OR kind = $2) \
                 AND ($3 IS NULL OR seq < $3) \
             ORDER BY seq DESC LIMIT $4"
        );
        Ok(reader!(self, |db| sqlx::query_as(&q)
            .bind(f.status.map(Status::as_str))
            .bind(&f.kind)
            .bind(f.before_seq)
            .bind(f.limit)
            .fetch_all(db)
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
    ) -> String {
        format!(
            "UPDATE {table} SET status = 'running', attempts = attempts + 1, started_at = $1, \
                 progress_done = 0, node_id = $2, lease_expires_ms = $3 \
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
    ) -> Result<Liveness, StoreError> {
        let row: Option<(bool,)> = writer!(self, |db| {
            sqlx::query_as(
                "UPDATE studies SET progress_done = $1, progress_total = $2, lease_expires_ms = $3 \
                 WHERE id = $4 AND status = 'running' AND node_id = $5 AND attempts = $6 \
                 RETURNING cancel_requested",
            )
            .bind(int(done))
            .bind(int(total))
            .bind(lease_until_ms)
            .bind(id)
            .bind(claim.node)
            .bind(claim.attempt)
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

/// A scratch PostgreSQL database for tests: created fresh on the server named by
/// `ROCKSTUDY_TEST_PG` (default: the local trust-auth server), dropped on `cleanup`.
#[doc(hidden)]
pub mod testing {
    use sqlx::{Connection, PgConnection};

    /// The server tests use.
    pub fn server_url() -> String {
        std::env::var("ROCKSTUDY_TEST_PG")
            .unwrap_or_else(|_| "postgres://postgres@127.0.0.1:5432/postgres".into())
    }

    /// A new empty database; its URL. Panics when no server answers: the tests that
    /// need one are `#[ignore]`d, and a test that runs must not pass without its server.
    pub async fn scratch_database() -> String {
        let server = server_url();
        let mut conn = match PgConnection::connect(&server).await {
            Ok(c) => c,
            Err(e) => panic!(
                "this test needs PostgreSQL at {server} (set ROCKSTUDY_TEST_PG; .ci/run \
                 starts one): {e}"
            ),
        };
        let name = format!("rockstudy_test_{}", uuid::Uuid::new_v4().simple());
        sqlx::query(&format!("CREATE DATABASE {name}"))
            .execute(&mut conn)
            .await
            .expect("create scratch database");
        let base = server.rsplit_once('/').map_or(server.as_str(), |(b, _)| b);
        format!("{base}/{name}")
    }

    /// Drop a scratch database (best effort; leftovers are named `rockstudy_test_*`).
    pub async fn cleanup(url: &str) {
        let server = server_url();
        let Some((_, name)) = url.rsplit_once('/') else {
            return;
        };
        if let Ok(mut conn) = PgConnection::connect(&server).await {
            let _ = sqlx::query(&format!("DROP DATABASE IF EXISTS {name} WITH (FORCE)"))
                .execute(&mut conn)
                .await;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A store on `backend` (PostgreSQL: a scratch database of the test server, which
    /// must answer; those tests are `#[ignore]`d and run by `.ci/run`).
    async fn stores(backend: Backend) -> Vec<(Store, Box<dyn std::any::Any>, Option<String>)> {
        match backend {
            Backend::Sqlite => {
                let dir = tempfile::tempdir().unwrap();
                let path = dir.path().join("with space?#.db").display().to_string();
                vec![(Store::connect(&path).await.unwrap(), Box::new(dir), None)]
            }
            Backend::Postgres => {
                let url = testing::scratch_database().await;
                vec![(Store::connect(&url).await.unwrap(), Box::new(()), Some(url))]
            }
        }
    }

    /// Each listed test (an `async fn(Backend)` of this module) as a test on SQLite, in
    /// `sqlite::`, and one on PostgreSQL, in `postgres::`: ignored by a plain `cargo test`
    /// (a missing server must not pass as a skipped test), run by `.ci/run` with
    /// `cargo test --release --lib -- --ignored service::store::tests::postgres::`.
    macro_rules! on_both_backends {
        ($($name:ident),* $(,)?) => {
            mod sqlite {
                $(
                    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
                    async fn $name() {
                        super::$name(super::Backend::Sqlite).await
                    }
                )*
            }
            mod postgres {
                $(
                    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
                    #[ignore = "needs PostgreSQL; run by .ci/run"]
                    async fn $name() {
                        super::$name(super::Backend::Postgres).await
                    }
                )*
            }
        };
    }

    on_both_backends!(
        the_queue_limit_holds_for_concurrent_submissions_from_many_nodes,
        concurrent_claims_never_hand_out_a_study_twice,
        recovery_requeues_running_studies_and_fails_those_out_of_attempts,
        an_expired_lease_is_taken_over_and_the_old_claim_is_fenced_off,
        a_cancel_whose_coordinator_died_ends_the_study_when_the_lease_expires,
        chunks_are_served_in_fair_virtual_time_across_studies,
        chunks_are_claimed_once_renewed_fenced_and_reused,
        nodes_register_heartbeat_and_show_their_work,
        idempotency_keys_and_the_queue_limit,
        the_result_and_the_state_are_written_together,
        the_quick_lane_claims_only_quick_work_and_a_demoted_one_leaves_it,
        retention_deletes_ended_studies_by_age_then_by_bytes_oldest_first,
    );

    async fn done(v: Vec<(Store, Box<dyn std::any::Any>, Option<String>)>) {
        for (s, _, url) in v {
            s.close().await;
            if let Some(u) = url {
                testing::cleanup(&u).await;
            }
        }
    }

    fn new(key: Option<&str>) -> NewStudy {
        NewStudy {
            kind: "simulate".into(),
            spec: serde_json::json!({"kind":"simulate","speed_mph":15}),
            total: 1,
            idempotency_key: key.map(str::to_string),
            quick: false,
        }
    }

    fn lease() -> i64 {
        now_ms() + 30_000
    }

    async fn concurrent_claims_never_hand_out_a_study_twice(backend: Backend) {
        let all_stores = stores(backend).await;
        for (s, ..) in &all_stores {
            for _ in 0..50 {
                assert!(matches!(
                    s.insert(new(None), 1000).await.unwrap(),
                    Inserted::Created(_)
                ));
            }
            let mut tasks = Vec::new();
            for n in 0..8 {
                let s = s.clone();
                tasks.push(tokio::spawn(async move {
                    let mut got = Vec::new();
                    while let Some(r) = s
                        .claim_study(&format!("n{n}"), lease(), 3, Lane::Normal)
                        .await
                        .unwrap()
                    {
                        got.push(r.id);
                    }
                    got
                }));
            }
            let mut all = Vec::new();
            for t in tasks {
                all.extend(t.await.unwrap());
            }
            let n = all.len();
            all.sort();
            all.dedup();
            assert_eq!((n, all.len()), (50, 50), "{:?}", s.backend());
        }
        done(all_stores).await;
    }

    async fn recovery_requeues_running_studies_and_fails_those_out_of_attempts(backend: Backend) {
        let all = stores(backend).await;
        for (s, ..) in &all {
            s.insert(new(None), 10).await.unwrap();
            s.insert(new(None), 10).await.unwrap();
            let a = s
                .claim_study("n", lease(), 3, Lane::Normal)
                .await
                .unwrap()
                .unwrap();
            assert_eq!(s.recover(3).await.unwrap(), (1, 0));
            let a2 = s
                .claim_study("n", lease(), 3, Lane::Normal)
                .await
                .unwrap()
                .unwrap();
            assert_eq!((a2.id.as_str(), a2.attempts), (a.id.as_str(), 2));
            assert_eq!(s.recover(2).await.unwrap(), (0, 1));
            let row = s.get(&a.id).await.unwrap().unwrap();
            assert_eq!(row.status().unwrap(), Status::Failed);
            assert!(row.error.unwrap().contains("gave up after 2 attempts"));
        }
        done(all).await;
    }

    fn c(node: &str, attempt: i64) -> Claim<'_> {
        Claim { node, attempt }
    }

    async fn an_expired_lease_is_taken_over_and_the_old_claim_is_fenced_off(backend: Backend) {
        let all = stores(backend).await;
        for (s, ..) in &all {
            s.insert(new(None), 10).await.unwrap();
            let a = s
                .claim_study("old", now_ms() - 1, 3, Lane::Normal)
                .await
                .unwrap()
                .unwrap();
            let b = s
                .claim_study("new", lease(), 3, Lane::Normal)
                .await
                .unwrap()
                .unwrap();
            assert_eq!((a.id.as_str(), b.attempts), (b.id.as_str(), 2));
            assert_eq!(b.node_id.as_deref(), Some("new"));
            let old = c("old", a.attempts);
            assert_eq!(
                s.renew_study(&a.id, old, lease(), 1, 1).await.unwrap(),
                Liveness::Stop
            );
            let result = Outcome::Succeeded {
                result: "{}".into(),
            };
            assert!(s.finish(&a.id, old, &result).await.unwrap().is_none());
            // The old claim cannot plan either.
            let plan = [NewChunk {
                idx: 0,
                tasks: "[]".into(),
                simulations: 1,
            }];
            assert!(matches!(
                s.ensure_batch(&a.id, old, 0, "d", &plan, false).await,
                Err(StoreError::Fenced(_))
            ));
            let new_claim = c("new", b.attempts);
            assert_eq!(
                s.renew_study(&a.id, new_claim, lease(), 1, 1)
                    .await
                    .unwrap(),
                Liveness::Continue
            );
            assert!(s.finish(&a.id, new_claim, &result).await.unwrap().is_some());

            // The same node claiming again after its own lease lapsed: the older claim
            // of that node is fenced off too.
            s.insert(new(None), 10).await.unwrap();
            let first = s
                .claim_study("n", now_ms() - 1, 3, Lane::Normal)
                .await
                .unwrap()
                .unwrap();
            let second = s
                .claim_study("n", lease(), 3, Lane::Normal)
                .await
                .unwrap()
                .unwrap();
            assert_eq!(first.id, second.id);
            assert_eq!(
                s.renew_study(&first.id, c("n", first.attempts), lease(), 0, 1)
                    .await
                    .unwrap(),
                Liveness::Stop
            );
            assert!(!s
                .requeue_interrupted(&first.id, c("n", first.attempts), false)
                .await
                .unwrap());
            assert!(s
                .requeue_interrupted(&first.id, c("n", second.attempts), false)
                .await
                .unwrap());

            // Out of attempts: an expired lease is not taken over but failed.
            s.insert(new(None), 10).await.unwrap();
            let x = s
                .claim_study("x", now_ms() - 1, 1, Lane::Normal)
                .await
                .unwrap();
            let x = match x {
                Some(r) if r.attempts == 1 => r,
                // The requeued study above came first; take the next one.
                _ => s
                    .claim_study("x", now_ms() - 1, 1, Lane::Normal)
                    .await
                    .unwrap()
                    .unwrap(),
            };
            assert!(s
                .claim_study("y", lease(), 1, Lane::Normal)
                .await
                .unwrap()
                .is_none_or(|r| r.id != x.id));
            let ended = s.reap_expired(1).await.unwrap();
            let failed = ended.iter().find(|r| r.id == x.id).unwrap();
            assert_eq!(failed.status().unwrap(), Status::Failed);
            assert!(failed.error.as_deref().unwrap().contains("node x stopped"));
        }
        done(all).await;
    }

    async fn a_cancel_whose_coordinator_died_ends_the_study_when_the_lease_expires(
        backend: Backend,
    ) {
        let all = stores(backend).await;
        for (s, ..) in &all {
            s.insert(new(None), 10).await.unwrap();
            let a = s
                .claim_study("dead", now_ms() - 1, 3, Lane::Normal)
                .await
                .unwrap()
                .unwrap();
            let plan = [NewChunk {
                idx: 0,
                tasks: "[1]".into(),
                simulations: 1,
            }];
            s.ensure_batch(&a.id, c("dead", a.attempts), 0, "d", &plan, false)
                .await
                .unwrap();
            s.request_cancel(&a.id).await.unwrap();
            // Not taken over (it is to be cancelled), but ended by the reaper.
            assert!(s
                .claim_study("other", lease(), 3, Lane::Normal)
                .await
                .unwrap()
                .is_none());
            let ended = s.reap_expired(3).await.unwrap();
            assert_eq!(ended.len(), 1);
            assert_eq!(ended[0].status().unwrap(), Status::Cancelled);
            let chunks = s.chunks_of(&a.id).await.unwrap();
            assert_eq!(chunks[0].status, "cancelled");
            assert!(s
                .claim_chunk("w", lease(), 3, Lane::Normal)
                .await
                .unwrap()
                .is_none());
        }
        done(all).await;
    }

    async fn chunks_are_served_in_fair_virtual_time_across_studies(backend: Backend) {
        let all = stores(backend).await;
        for (s, ..) in &all {
            let mut studies = Vec::new();
            for _ in 0..2 {
                s.insert(new(None), 10).await.unwrap();
                studies.push(
                    s.claim_study("c", lease(), 3, Lane::Normal)
                        .await
                        .unwrap()
                        .unwrap(),
                );
            }
            let plan = |n: i64, sims: u64| -> Vec<NewChunk> {
                (0..n)
                    .map(|i| NewChunk {
                        idx: i,
                        tasks: format!("[{i}]"),
                        simulations: sims,
                    })
                    .collect()
            };
            // A big study of 6 chunks of 10, then a small one of 2 chunks of 10.
            let (big, small) = (&studies[0], &studies[1]);
            s.ensure_batch(&big.id, c("c", big.attempts), 0, "b", &plan(6, 10), false)
                .await
                .unwrap();
            let first = s
                .claim_chunk("w", lease(), 3, Lane::Normal)
                .await
                .unwrap()
                .unwrap();
            assert_eq!((first.study_id.as_str(), first.idx), (big.id.as_str(), 0));
            s.ensure_batch(
                &small.id,
                c("c", small.attempts),
                0,
                "s",
                &plan(2, 10),
                false,
            )
            .await
            .unwrap();
            let order: Vec<(bool, i64)> = {
                let mut v = Vec::new();
                while let Some(ch) = s.claim_chunk("w", lease(), 3, Lane::Normal).await.unwrap() {
                    v.push((ch.study_id == small.id, ch.idx));
                }
                v
            };
            // The small study's chunks interleave with the big one's instead of waiting
            // behind all five.
            assert_eq!(
                order,
                vec![
                    (false, 1),
                    (true, 0),
                    (false, 2),
                    (true, 1),
                    (false, 3),
                    (false, 4),
                    (false, 5)
                ]
            );
        }
        done(all).await;
    }

    async fn chunks_are_claimed_once_renewed_fenced_and_reused(backend: Backend) {
        let all = stores(backend).await;
        for (s, ..) in &all {
            s.insert(new(None), 10).await.unwrap();
            let st = s
                .claim_study("c", lease(), 3, Lane::Normal)
                .await
                .unwrap()
                .unwrap();
            let coord = c("c", st.attempts);
            let plan: Vec<NewChunk> = (0..3)
                .map(|i| NewChunk {
                    idx: i,
                    tasks: format!("[{i}]"),
                    simulations: 2,
                })
                .collect();
            assert!(s
                .ensure_batch(&st.id, coord, 0, "d", &plan, false)
                .await
                .unwrap());
            // A rerun finds the batch planned (even when it would split it otherwise);
            // other tasks under the same batch number are refused.
            assert!(!s
                .ensure_batch(&st.id, coord, 0, "d", &plan[..1], false)
                .await
                .unwrap());
            assert!(s
                .ensure_batch(&st.id, coord, 0, "other", &plan, false)
                .await
                .is_err());
            assert_eq!(s.chunks_of(&st.id).await.unwrap().len(), 3);

            let c0 = s
                .claim_chunk("w1", lease(), 3, Lane::Normal)
                .await
                .unwrap()
                .unwrap();
            let c1 = s
                .claim_chunk("w2", now_ms() - 1, 3, Lane::Normal)
                .await
                .unwrap()
                .unwrap();
            assert_eq!((c0.idx, c1.idx), (0, 1));
            let w1 = c("w1", c0.attempts);
            assert_eq!(
                s.renew_chunk(c0.seq, w1, lease(), 1).await.unwrap(),
                Liveness::Continue
            );
            // c1's lease expired: w3 takes it over, w2 can no longer finish it.
            let c1b = s
                .claim_chunk("w3", lease(), 3, Lane::Normal)
                .await
                .unwrap()
                .unwrap();
            assert_eq!((c1b.seq, c1b.attempts), (c1.seq, 2));
            let out = |o: &str| ChunkOutcome::Done { output: o.into() };
            assert!(!s
                .finish_chunk(c1.seq, c("w2", c1.attempts), &out("[\"stale\"]"))
                .await
                .unwrap());
            assert!(s
                .finish_chunk(c1b.seq, c("w3", c1b.attempts), &out("[\"b\"]"))
                .await
                .unwrap());
            assert!(s.finish_chunk(c0.seq, w1, &out("[\"a\"]")).await.unwrap());
            let state = s.batch_state(&st.id, 0).await.unwrap();
            assert_eq!((state.total, state.done, state.complete()), (3, 2, false));
            assert_eq!(s.chunk_progress(&st.id).await.unwrap(), 4);
            // Out of attempts (cap 1 here): an expired chunk fails instead of being retried.
            let c2 = s
                .claim_chunk("w9", now_ms() - 1, 3, Lane::Normal)
                .await
                .unwrap()
                .unwrap();
            assert!(s
                .claim_chunk("w1", lease(), 1, Lane::Normal)
                .await
                .unwrap()
                .is_none());
            s.reap_expired(1).await.unwrap();
            let st2 = s.batch_state(&st.id, 0).await.unwrap();
            let (i, e) = st2.failed.clone().unwrap();
            assert_eq!(i, c2.idx);
            assert!(e.contains("gave up after 1 attempts: node w9"), "{e}");
            writer!(s, |db| sqlx::query(
                "UPDATE chunks SET status = 'queued', attempts = 0 WHERE seq = $1"
            )
            .bind(c2.seq)
            .execute(db)
            .await
            .unwrap()
            .rows_affected());
            let c2 = s
                .claim_chunk("w1", lease(), 3, Lane::Normal)
                .await
                .unwrap()
                .unwrap();
            assert!(s
                .requeue_chunk(c2.seq, c("w1", c2.attempts), false)
                .await
                .unwrap());
            let c2 = s
                .claim_chunk("w1", lease(), 3, Lane::Normal)
                .await
                .unwrap()
                .unwrap();
            assert_eq!(c2.attempts, 1);
            assert!(s
                .finish_chunk(c2.seq, c("w1", c2.attempts), &out("[\"c\"]"))
                .await
                .unwrap());
            assert!(s.batch_state(&st.id, 0).await.unwrap().complete());
            let outs = s.batch_outputs(&st.id, 0).await.unwrap();
            assert_eq!(
                outs,
                vec![
                    (0, "[\"a\"]".to_string()),
                    (1, "[\"b\"]".to_string()),
                    (2, "[\"c\"]".to_string())
                ]
            );
            let info = s.chunks_of(&st.id).await.unwrap();
            assert_eq!(info[1].node_id.as_deref(), Some("w3"));
            // Cancel reaches a running chunk through its heartbeat.
            s.ensure_batch(&st.id, coord, 1, "d1", &plan[..1], false)
                .await
                .unwrap();
            let ch = s
                .claim_chunk("w1", lease(), 3, Lane::Normal)
                .await
                .unwrap()
                .unwrap();
            s.request_cancel(&st.id).await.unwrap();
            assert_eq!(
                s.renew_chunk(ch.seq, c("w1", ch.attempts), lease(), 0)
                    .await
                    .unwrap(),
                Liveness::Stop
            );
            // Ending the study cancels waiting chunks and drops stored outputs.
            s.finish(&st.id, coord, &Outcome::Cancelled)
                .await
                .unwrap()
                .unwrap();
            assert!(s.batch_outputs(&st.id, 0).await.is_err());
            assert_eq!(
                s.batch_state(&st.id, 1).await.unwrap().failed.map(|f| f.0),
                Some(0)
            );
            assert!(s.delete(&st.id).await.unwrap());
            assert!(s.chunks_of(&st.id).await.unwrap().is_empty());
        }
        done(all).await;
    }

    async fn nodes_register_heartbeat_and_show_their_work(backend: Backend) {
        let all = stores(backend).await;
        for (s, ..) in &all {
            let info = NodeInfo {
                id: "node-1".into(),
                name: "w".into(),
                host: "h".into(),
                pid: 7,
                role: "worker".into(),
                slots: 2,
                version: "0".into(),
            };
            s.register_node(&info).await.unwrap();
            s.node_heartbeat("node-1").await.unwrap();
            s.insert(new(None), 10).await.unwrap();
            let st = s
                .claim_study("node-1", lease(), 3, Lane::Normal)
                .await
                .unwrap()
                .unwrap();
            let nodes = s.nodes(now_ms() - 60_000).await.unwrap();
            assert_eq!(nodes.len(), 1);
            assert_eq!(nodes[0].studies, vec![st.id.clone()]);
            s.node_stopped("node-1").await.unwrap();
            assert!(s.nodes(now_ms() - 60_000).await.unwrap()[0]
                .stopped_at
                .is_some());
        }
        done(all).await;
    }

    /// Defect: the limit was a COUNT and then an INSERT, so API nodes submitting at the
    /// same moment each saw room and together overfilled the queue.
    async fn the_queue_limit_holds_for_concurrent_submissions_from_many_nodes(backend: Backend) {
        const LIMIT: u64 = 5;
        let all = stores(backend).await;
        for (s, _, url) in &all {
            // Four API nodes (PostgreSQL: four pools on the one database).
            let mut nodes = vec![s.clone()];
            if let Some(url) = url {
                for _ in 0..3 {
                    nodes.push(Store::connect(url).await.unwrap());
                }
            }
            let tasks: Vec<_> = (0..48)
                .map(|i| {
                    let node = nodes[i % nodes.len()].clone();
                    tokio::spawn(async move { node.insert(new(None), LIMIT).await })
                })
                .collect();
            let mut created = 0;
            for t in tasks {
                match t.await.unwrap().unwrap() {
                    Inserted::Created(_) => created += 1,
                    Inserted::QueueFull => {}
                    Inserted::Existing(row) => panic!("no key, yet existing: {row:?}"),
                }
            }
            assert_eq!(created, LIMIT, "studies accepted");
            assert_eq!(s.counts().await.unwrap()[&Status::Queued], LIMIT as i64);
            for n in nodes.iter().skip(1) {
                n.close().await;
            }
        }
        done(all).await;
    }

    async fn idempotency_keys_and_the_queue_limit(backend: Backend) {
        let all = stores(backend).await;
        for (s, ..) in &all {
            let Inserted::Created(a) = s.insert(new(Some("k")), 2).await.unwrap() else {
                panic!()
            };
            let Inserted::Existing(b) = s.insert(new(Some("k")), 2).await.unwrap() else {
                panic!()
            };
            assert_eq!(a.id, b.id);
            s.insert(new(None), 2).await.unwrap();
            assert!(matches!(
                s.insert(new(None), 2).await.unwrap(),
                Inserted::QueueFull
            ));
        }
        done(all).await;
    }

    async fn the_result_and_the_state_are_written_together(backend: Backend) {
        let all = stores(backend).await;
        for (s, ..) in &all {
            s.insert(new(None), 10).await.unwrap();
            let r = s
                .claim_study("n", lease(), 3, Lane::Normal)
                .await
                .unwrap()
                .unwrap();
            let done = s
                .finish(
                    &r.id,
                    c("n", r.attempts),
                    &Outcome::Succeeded {
                        result: "{\"kind\":\"simulate\"}".into(),
                    },
                )
                .await
                .unwrap()
                .unwrap();
            assert_eq!(done.status().unwrap(), Status::Succeeded);
            assert_eq!(done.progress_done, done.progress_total);
            assert!(s.result(&r.id).await.unwrap().is_some());
            // A second finish (the study is no longer running) changes nothing.
            assert!(s
                .finish(&r.id, c("n", r.attempts), &Outcome::Cancelled)
                .await
                .unwrap()
                .is_none());
            assert!(s.delete(&r.id).await.unwrap());
            assert!(s.result(&r.id).await.unwrap().is_none());
            let filter = ListFilter {
                status: Some(Status::Queued),
                kind: Some("simulate".into()),
                before_seq: Some(1_000_000),
                limit: 10,
            };
            assert!(s.list(&filter).await.unwrap().is_empty());
        }
        done(all).await;
    }

    /// A real SQLite fault, not a mock: the writer connection limited to a few more pages
    /// (`max_page_count`, per connection) runs out of room like a full disk.
    #[tokio::test]
    async fn a_full_database_is_a_transient_error_and_never_an_acknowledged_loss() {
        let dir = tempfile::tempdir().unwrap();
        let s = Store::connect(&dir.path().join("f.db").display().to_string())
            .await
            .unwrap();
        let Pools::Sqlite { writer, .. } = &s.pools else {
            panic!()
        };
        let (pages,): (i64,) = sqlx::query_as("PRAGMA page_count")
            .fetch_one(writer)
            .await
            .unwrap();
        sqlx::query(&format!("PRAGMA max_page_count = {}", pages + 8))
            .execute(writer)
            .await
            .unwrap();
        let big = |n: usize| NewStudy {
            spec: serde_json::json!({"kind":"simulate","pad":"x".repeat(n)}),
            ..new(None)
        };
        let mut full = None;
        for _ in 0..20 {
            match s.insert(big(20_000), 1000).await {
                Ok(_) => {}
                Err(e) => {
                    full = Some(e);
                    break;
                }
            }
        }
        let e = full.expect("the limited database filled up");
        assert!(e.is_transient(), "{e}");
        assert!(e.to_string().contains("full"), "{e}");
        // Whatever comes next is either committed (and readable by everyone) or an
        // error: never acknowledged and lost.
        for _ in 0..5 {
            if let Ok(Inserted::Created(row)) = s.insert(new(None), 1000).await {
                assert!(
                    s.get(&row.id).await.unwrap().is_some(),
                    "acknowledged, not stored"
                );
            }
        }
        // A read-only database is transient too (it may be remounted), a constraint
        // violation is not.
        sqlx::query("PRAGMA query_only = ON")
            .execute(writer)
            .await
            .unwrap();
        let ro = s.insert(new(None), 1000).await.unwrap_err();
        assert!(ro.is_transient(), "{ro}");
        sqlx::query("PRAGMA query_only = OFF")
            .execute(writer)
            .await
            .unwrap();
        let Inserted::Created(row) = s.insert(new(None), 1000).await.unwrap() else {
            panic!()
        };
        let dup = writer!(s, |db| sqlx::query(
            "INSERT INTO studies (id, kind, status, spec, progress_total, created_at) \
             VALUES ($1, 'simulate', 'queued', '{}', 1, 'now')"
        )
        .bind(&row.id)
        .execute(db)
        .await
        .map(|_| ()));
        let dup = StoreError::Db(dup.unwrap_err());
        assert!(!dup.is_transient(), "{dup}");
        assert!(!StoreError::Corrupt("x".into()).is_transient());
        s.close().await;
    }

    #[test]
    fn statuses_are_named_as_serde_names_them_and_parse_back() {
        for s in Status::ALL {
            let serde = serde_json::to_value(s).unwrap();
            assert_eq!(serde.as_str(), Some(s.as_str()));
            assert_eq!(s.to_string(), s.as_str());
            assert_eq!(s.as_str().parse::<Status>(), Ok(*s));
        }
        assert_eq!(
            Status::ALL.iter().map(|s| s.as_str()).collect::<Vec<_>>(),
            ["queued", "running", "succeeded", "failed", "cancelled"]
        );
        assert_eq!(
            "done".parse::<Status>(),
            Err(
                "unknown status `done`; one of queued, running, succeeded, failed, cancelled"
                    .into()
            )
        );
        let chunk: Vec<&str> = <ChunkStatus as strum::VariantArray>::VARIANTS
            .iter()
            .map(|s| s.as_str())
            .collect();
        assert_eq!(chunk, ["queued", "running", "done", "failed", "cancelled"]);
    }

    #[test]
    fn postgres_connection_and_resource_errors_are_transient() {
        for c in [
            "08006", "08001", "57P01", "57P03", "53100", "53300", "40001", "58030",
        ] {
            assert!(pg_code_is_transient(c), "{c}");
        }
        for c in ["23505", "42P01", "22P02", "XX001"] {
            assert!(!pg_code_is_transient(c), "{c}");
        }
        // SQLITE_IOERR_WRITE (778) and SQLITE_BUSY_SNAPSHOT (517) by their primary code.
        assert!(sqlite_code_is_transient(778) && sqlite_code_is_transient(517));
        assert!(!sqlite_code_is_transient(19) && !sqlite_code_is_transient(11));
    }

    async fn the_quick_lane_claims_only_quick_work_and_a_demoted_one_leaves_it(backend: Backend) {
        let all = stores(backend).await;
        for (s, ..) in &all {
            let quick = |q: bool| NewStudy {
                quick: q,
                ..new(None)
            };
            s.insert(quick(false), 10).await.unwrap();
            s.insert(quick(true), 10).await.unwrap();
            let q = s
                .claim_study("n", lease(), 3, Lane::Quick)
                .await
                .unwrap()
                .unwrap();
            assert!(q.quick);
            assert!(s
                .claim_study("n", lease(), 3, Lane::Quick)
                .await
                .unwrap()
                .is_none());
            // Chunks of a quick study are quick when small enough.
            let plan: Vec<NewChunk> = [1, QUICK_MAX_SIMULATIONS + 1]
                .iter()
                .enumerate()
                .map(|(i, &n)| NewChunk {
                    idx: i as i64,
                    tasks: format!("[{i}]"),
                    simulations: n,
                })
                .collect();
            let claim = c("n", q.attempts);
            s.ensure_batch(&q.id, claim, 0, "d", &plan, true)
                .await
                .unwrap();
            assert_eq!(s.batch_state(&q.id, 0).await.unwrap().slow, 1);
            let ch = s
                .claim_chunk("w", lease(), 3, Lane::Quick)
                .await
                .unwrap()
                .unwrap();
            assert_eq!(ch.idx, 0);
            assert!(s
                .claim_chunk("w", lease(), 3, Lane::Quick)
                .await
                .unwrap()
                .is_none());
            // Demoted: back to the queue, attempt not counted, for the normal lane only.
            assert!(s
                .requeue_chunk(ch.seq, c("w", ch.attempts), true)
                .await
                .unwrap());
            assert!(s
                .claim_chunk("w", lease(), 3, Lane::Quick)
                .await
                .unwrap()
                .is_none());
            assert_eq!(s.batch_state(&q.id, 0).await.unwrap().slow, 2);
            let again = s
                .claim_chunk("w", lease(), 3, Lane::Normal)
                .await
                .unwrap()
                .unwrap();
            assert_eq!((again.seq, again.attempts), (ch.seq, 1));
            assert!(s.requeue_interrupted(&q.id, claim, true).await.unwrap());
            assert!(s
                .claim_study("n", lease(), 3, Lane::Quick)
                .await
                .unwrap()
                .is_none());
            let row = s.get(&q.id).await.unwrap().unwrap();
            assert!(!row.quick && row.attempts == 0);
            assert!(row.stored_bytes > 0);
        }
        done(all).await;
    }

    async fn retention_deletes_ended_studies_by_age_then_by_bytes_oldest_first(backend: Backend) {
        let all = stores(backend).await;
        for (s, ..) in &all {
            let mut ended = Vec::new();
            for _ in 0..4 {
                let Inserted::Created(_) = s.insert(new(None), 100).await.unwrap() else {
                    panic!()
                };
                let r = s
                    .claim_study("n", lease(), 3, Lane::Normal)
                    .await
                    .unwrap()
                    .unwrap();
                let result = Outcome::Succeeded {
                    result: format!("{{\"pad\":\"{}\"}}", "y".repeat(1000)),
                };
                let done = s.finish(&r.id, c("n", r.attempts), &result).await.unwrap();
                assert!(done.unwrap().stored_bytes > 1000);
                ended.push(r.id);
            }
            let Inserted::Created(waiting) = s.insert(new(None), 100).await.unwrap() else {
                panic!()
            };
            // The first two ended long ago.
            for id in &ended[..2] {
                writer!(s, |db| sqlx::query(
                    "UPDATE studies SET finished_at = '2020-01-01T00:00:00.000Z' WHERE id = $1"
                )
                .bind(id)
                .execute(db)
                .await
                .unwrap()
                .rows_affected());
            }
            let before = s.stored_bytes().await.unwrap();
            let r = s
                .apply_retention(Some("2021-01-01T00:00:00.000Z"), None, None)
                .await
                .unwrap();
            assert_eq!((r.by_age, r.by_bytes), (2, 0));
            assert_eq!(r.stored_bytes, before - r.bytes_freed);
            assert!(s.get(&ended[0]).await.unwrap().is_none());
            assert!(s.result(&ended[1]).await.unwrap().is_none());
            // Over the byte limit: the oldest ended study goes; the queued one stays
            // even when the limit cannot be met.
            let r = s
                .apply_retention(None, Some(r.stored_bytes - 1), None)
                .await
                .unwrap();
            assert_eq!(r.by_bytes, 1);
            assert!(s.get(&ended[2]).await.unwrap().is_none());
            assert!(s.get(&ended[3]).await.unwrap().is_some());
            let r = s.apply_retention(None, Some(1), None).await.unwrap();
            assert_eq!(r.by_bytes, 1);
            assert!(s.get(&waiting.id).await.unwrap().is_some());
            assert_eq!(s.stored_bytes().await.unwrap(), r.stored_bytes);
        }
        done(all).await;
    }
}
