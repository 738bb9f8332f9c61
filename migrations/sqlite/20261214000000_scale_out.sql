-- Scale-out: leases on studies, chunks of fanned-out studies, and the node registry.
-- The PostgreSQL twin is migrations/postgres/20261214000000_scale_out.sql (same tables,
-- same columns; only the column types and identity syntax differ).

-- The node coordinating a running study, and until when its lease holds [Unix ms].
ALTER TABLE studies ADD COLUMN node_id TEXT;
ALTER TABLE studies ADD COLUMN lease_expires_ms INTEGER;

-- One row per planned batch of a study: its digest (a rerun of the study must plan the
-- same tasks) and how many chunks it was split into (the split may differ between runs;
-- the first plan stays).
CREATE TABLE batches (
    study_id   TEXT    NOT NULL REFERENCES studies (id) ON DELETE CASCADE,
    batch      INTEGER NOT NULL,
    digest     TEXT    NOT NULL,
    chunks     INTEGER NOT NULL,
    created_at TEXT    NOT NULL,
    PRIMARY KEY (study_id, batch)
);

CREATE TABLE chunks (
    seq              INTEGER PRIMARY KEY AUTOINCREMENT,
    study_id         TEXT    NOT NULL REFERENCES studies (id) ON DELETE CASCADE,
    batch            INTEGER NOT NULL,
    idx              INTEGER NOT NULL,
    status           TEXT    NOT NULL
        CHECK (status IN ('queued', 'running', 'done', 'failed', 'cancelled')),
    tasks            TEXT    NOT NULL,
    simulations      INTEGER NOT NULL,
    -- Virtual time [simulations]: chunks are served in this order (fair queuing).
    vt               INTEGER NOT NULL,
    progress_done    INTEGER NOT NULL DEFAULT 0,
    attempts         INTEGER NOT NULL DEFAULT 0,
    node_id          TEXT,
    lease_expires_ms INTEGER,
    output           TEXT,
    error            TEXT,
    created_at       TEXT    NOT NULL,
    started_at       TEXT,
    finished_at      TEXT,
    UNIQUE (study_id, batch, idx)
);

-- Claims take the smallest virtual time first; planning reads the smallest waiting one
-- and the largest of all.
CREATE INDEX chunks_status_vt ON chunks (status, vt, seq);
CREATE INDEX chunks_vt ON chunks (vt);

CREATE TABLE nodes (
    id           TEXT    PRIMARY KEY,
    name         TEXT    NOT NULL,
    host         TEXT    NOT NULL,
    pid          INTEGER NOT NULL,
    role         TEXT    NOT NULL,
    slots        INTEGER NOT NULL,
    version      TEXT    NOT NULL,
    started_at   TEXT    NOT NULL,
    heartbeat_ms INTEGER NOT NULL,
    stopped_at   TEXT
);
