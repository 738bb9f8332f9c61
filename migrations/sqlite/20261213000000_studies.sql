-- The durable study queue and its results.
CREATE TABLE studies (
    seq              INTEGER PRIMARY KEY AUTOINCREMENT,
    id               TEXT    NOT NULL UNIQUE,
    kind             TEXT    NOT NULL,
    status           TEXT    NOT NULL
        CHECK (status IN ('queued', 'running', 'succeeded', 'failed', 'cancelled')),
    spec             TEXT    NOT NULL,
    idempotency_key  TEXT    UNIQUE,
    progress_done    INTEGER NOT NULL DEFAULT 0,
    progress_total   INTEGER NOT NULL,
    attempts         INTEGER NOT NULL DEFAULT 0,
    error            TEXT,
    cancel_requested INTEGER NOT NULL DEFAULT 0,
    created_at       TEXT    NOT NULL,
    started_at       TEXT,
    finished_at      TEXT
);

CREATE INDEX studies_status_seq ON studies (status, seq);
CREATE INDEX studies_kind_seq ON studies (kind, seq);

CREATE TABLE results (
    study_id TEXT PRIMARY KEY REFERENCES studies (id) ON DELETE CASCADE,
    body     TEXT NOT NULL
);
