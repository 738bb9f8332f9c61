//! Errors of the store, and which of them are worth retrying.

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
pub(super) fn sqlite_code_is_transient(extended: i32) -> bool {
    matches!(extended & 0xff, 5 | 6 | 7 | 8 | 10 | 13 | 14 | 15)
}

/// PostgreSQL SQLSTATEs: class 08 (connection exception), 53 (insufficient resources:
/// disk full, out of memory, too many connections), 57P (operator intervention:
/// shutdown, crash, cannot connect now), 58 (system error: I/O), serialization failure,
/// deadlock, lock not available, read-only transaction (a standby).
pub(super) fn pg_code_is_transient(code: &str) -> bool {
    code.starts_with("08")
        || code.starts_with("53")
        || code.starts_with("57P")
        || code.starts_with("58")
        || matches!(code, "40001" | "40P01" | "55P03" | "25006")
}
