-- Reliability: the quick lane of a node and the bytes each study keeps in the database
-- (retention by size). The PostgreSQL twin is
-- migrations/postgres/20261215000000_reliability.sql (same columns).

-- A study small enough for a node's quick lane (at most 64 simulations when submitted);
-- cleared when it turns out to run longer than the lane allows.
ALTER TABLE studies ADD COLUMN quick INTEGER NOT NULL DEFAULT 0;
-- Bytes of the study's spec, result and chunk task lists (what retention counts).
ALTER TABLE studies ADD COLUMN stored_bytes INTEGER NOT NULL DEFAULT 0;
-- A chunk of a quick study that the quick lane may run.
ALTER TABLE chunks ADD COLUMN quick INTEGER NOT NULL DEFAULT 0;

UPDATE studies SET stored_bytes = LENGTH(CAST(spec AS BLOB))
    + COALESCE((SELECT LENGTH(CAST(r.body AS BLOB)) FROM results r WHERE r.study_id = studies.id), 0)
    + COALESCE((SELECT SUM(LENGTH(CAST(c.tasks AS BLOB))) FROM chunks c WHERE c.study_id = studies.id), 0);

-- Retention deletes ended studies oldest first.
CREATE INDEX studies_finished_at ON studies (finished_at);
