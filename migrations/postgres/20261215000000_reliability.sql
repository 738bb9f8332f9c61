-- Reliability: the quick lane of a node and the bytes each study keeps in the database
-- (retention by size). The SQLite twin is migrations/sqlite/20261215000000_reliability.sql
-- (same columns).

-- A study small enough for a node's quick lane (at most 64 simulations when submitted);
-- cleared when it turns out to run longer than the lane allows.
ALTER TABLE studies ADD COLUMN quick BOOLEAN NOT NULL DEFAULT FALSE;
-- Bytes of the study's spec, result and chunk task lists (what retention counts).
ALTER TABLE studies ADD COLUMN stored_bytes BIGINT NOT NULL DEFAULT 0;
-- A chunk of a quick study that the quick lane may run.
ALTER TABLE chunks ADD COLUMN quick BOOLEAN NOT NULL DEFAULT FALSE;

UPDATE studies SET stored_bytes = octet_length(spec)
    + COALESCE((SELECT octet_length(r.body) FROM results r WHERE r.study_id = studies.id), 0)
    + COALESCE((SELECT SUM(octet_length(c.tasks)) FROM chunks c WHERE c.study_id = studies.id), 0);

-- Retention deletes ended studies oldest first.
CREATE INDEX studies_finished_at ON studies (finished_at);
