-- Design review: a study's name, tags and notes (issue 16). The PostgreSQL twin is
-- migrations/postgres/20261216000000_labels.sql (same columns).

-- At most 200 characters; NULL when unnamed.
ALTER TABLE studies ADD COLUMN name TEXT;
-- A JSON array of at most 20 strings of at most 40 characters ('[]' when untagged).
ALTER TABLE studies ADD COLUMN tags TEXT NOT NULL DEFAULT '[]';
-- At most 10 000 characters; NULL when none.
ALTER TABLE studies ADD COLUMN notes TEXT;
