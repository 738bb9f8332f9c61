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
mod error;
mod leases;
mod nodes;
mod retention;
mod studies;
mod types;

pub use chunks::{BatchState, ChunkEnd, ChunkInfo, ChunkOutcome, ChunkRow, ChunkStatus, NewChunk};
pub use error::StoreError;
pub use nodes::{NodeInfo, NodeRow, NodeState};
pub use retention::Retained;
pub(crate) use types::int;
pub use types::{
    now, now_ms, Claim, Inserted, Lane, ListFilter, Liveness, NewStudy, Outcome, Status, StudyRow,
    QUICK_MAX_SIMULATIONS,
};

use std::str::FromStr;
use std::time::Duration;

use sqlx::postgres::{PgConnectOptions, PgPoolOptions};
use sqlx::sqlite::{
    SqliteAutoVacuum, SqliteConnectOptions, SqliteJournalMode, SqlitePoolOptions, SqliteSynchronous,
};
use sqlx::Connection as _;
use sqlx::{PgPool, SqlitePool};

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
mod tests;
