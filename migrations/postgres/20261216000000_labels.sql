-- Design review: a study's name, tags and notes (issue 16). The SQLite twin is
-- migrations/sqlite/20261216000000_labels.sql (same columns).

-- At most 200 characters; NULL when unnamed.
ALTER TABLE studies ADD COLUMN name TEXT;
-- A JSON array of at most 20 strings of at most 40 characters ('[]' when untagged).
ALTER TABLE studies ADD COLUMN tags TEXT NOT NULL DEFAULT '[]';
-- At most 10 000 characters; NULL when none.
ALTER TABLE studies ADD COLUMN notes TEXT;
-- Id prefix lookups (`id LIKE 'a0a54a12%'`): an index the planner can use for a
-- prefix pattern whatever the database's collation.
CREATE INDEX studies_id_prefix ON studies (id text_pattern_ops);
