-- A running optimization's best design so far (issue 16): the JSON of
-- rockstudy_core::study::Interim, written with the lease renewals by the coordinating
-- node and cleared when a run (re)starts. NULL for every other study.
ALTER TABLE studies ADD COLUMN progress_best TEXT;
