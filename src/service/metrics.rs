//! In-process counters and the study duration histogram, rendered as Prometheus text
//! together with the per-state counts of the database.

use std::collections::HashMap;
use std::fmt::Write;
use std::sync::Mutex;

use crate::service::store::{Retained, Status};

/// Upper bounds of the duration histogram buckets [s].
const BUCKETS: [f64; 12] = [
    0.01, 0.05, 0.1, 0.5, 1.0, 5.0, 10.0, 30.0, 60.0, 300.0, 1800.0, 3600.0,
];

#[derive(Debug, Default)]
struct Inner {
    /// Cumulative counts per bucket (not yet cumulative: one slot per bucket + overflow).
    buckets: [u64; BUCKETS.len() + 1],
    sum: f64,
    count: u64,
    finished: HashMap<&'static str, u64>,
    requeued_on_start: u64,
    chunks_done: u64,
    chunks_failed: u64,
    retained_by_age: u64,
    retained_by_bytes: u64,
    /// Bytes kept in the database as of the last retention pass.
    stored_bytes: Option<u64>,
}

/// The cluster as the database shows it.
#[derive(Debug, Clone, Default)]
pub struct Cluster {
    /// Nodes by state (`alive`, `lost`, `stopped`).
    pub nodes: Vec<(&'static str, i64)>,
    /// Compute slots of the alive nodes.
    pub slots: i64,
    /// Chunks by status.
    pub chunks: Vec<(String, i64)>,
}

/// Metrics of this process.
#[derive(Debug, Default)]
pub struct Metrics {
    inner: Mutex<Inner>,
}

impl Metrics {
    pub fn new() -> Self {
        Self::default()
    }

    /// A run ended with `status` after `seconds` of wall time.
    pub fn record_finished(&self, status: Status, seconds: f64) {
        let Ok(mut m) = self.inner.lock() else {
            return;
        };
        let slot = BUCKETS
            .iter()
            .position(|b| seconds <= *b)
            .unwrap_or(BUCKETS.len());
        m.buckets[slot] += 1;
        m.sum += seconds;
        m.count += 1;
        *m.finished.entry(status.as_str()).or_default() += 1;
    }

    /// A study ended without running (cancelled while queued): counted, not timed.
    pub fn record_ended_unrun(&self, status: Status) {
        if let Ok(mut m) = self.inner.lock() {
            *m.finished.entry(status.as_str()).or_default() += 1;
        }
    }

    /// A chunk run of this process ended (done or failed).
    pub fn record_chunk(&self, done: bool) {
        if let Ok(mut m) = self.inner.lock() {
            if done {
                m.chunks_done += 1;
            } else {
                m.chunks_failed += 1;
            }
        }
    }

    /// A retention pass ran.
    pub fn record_retention(&self, r: &Retained) {
        if let Ok(mut m) = self.inner.lock() {
            m.retained_by_age += r.by_age;
            m.retained_by_bytes += r.by_bytes;
            m.stored_bytes = Some(r.stored_bytes);
        }
    }

    pub fn record_requeued(&self, n: u64) {
        if let Ok(mut m) = self.inner.lock() {
            m.requeued_on_start += n;
        }
    }

    /// Prometheus text exposition format (version 0.0.4).
    pub fn render(
        &self,
        counts: &HashMap<Status, i64>,
        workers: usize,
        cluster: &Cluster,
    ) -> String {
        let mut out = String::new();
        let get = |s: Status| counts.get(&s).copied().unwrap_or(0);
        let _ = writeln!(
            out,
            "# HELP rockstudy_queue_depth Studies waiting to run.\n\
             # TYPE rockstudy_queue_depth gauge\nrockstudy_queue_depth {}",
            get(Status::Queued)
        );
        let _ = writeln!(
            out,
            "# HELP rockstudy_running Studies running now.\n\
             # TYPE rockstudy_running gauge\nrockstudy_running {}",
            get(Status::Running)
        );
        let _ = writeln!(
            out,
            "# HELP rockstudy_workers Studies that may run at the same time.\n\
             # TYPE rockstudy_workers gauge\nrockstudy_workers {workers}"
        );
        let _ = writeln!(
            out,
            "# HELP rockstudy_studies Studies in the database by status.\n# TYPE rockstudy_studies gauge"
        );
        for s in Status::ALL {
            let _ = writeln!(
                out,
                "rockstudy_studies{{status=\"{}\"}} {}",
                s.as_str(),
                get(s)
            );
        }
        let _ = writeln!(
            out,
            "# HELP rockstudy_nodes Nodes heard from in the last day, by state.\n# TYPE rockstudy_nodes gauge"
        );
        for state in ["alive", "lost", "stopped"] {
            let n = cluster
                .nodes
                .iter()
                .find(|(s, _)| *s == state)
                .map_or(0, |(_, n)| *n);
            let _ = writeln!(out, "rockstudy_nodes{{state=\"{state}\"}} {n}");
        }
        let _ = writeln!(
            out,
            "# HELP rockstudy_cluster_slots Compute slots of the alive nodes.\n\
             # TYPE rockstudy_cluster_slots gauge\nrockstudy_cluster_slots {}",
            cluster.slots
        );
        let _ = writeln!(
            out,
            "# HELP rockstudy_chunks Chunks of fanned-out studies in the database, by status.\n# TYPE rockstudy_chunks gauge"
        );
        for status in ["queued", "running", "done", "failed", "cancelled"] {
            let n = cluster
                .chunks
                .iter()
                .find(|(s, _)| s == status)
                .map_or(0, |(_, n)| *n);
            let _ = writeln!(out, "rockstudy_chunks{{status=\"{status}\"}} {n}");
        }
        let Ok(m) = self.inner.lock() else {
            return out;
        };
        let _ = writeln!(
            out,
            "# HELP rockstudy_chunk_runs_total Chunk runs that ended in this process, by outcome.\n\
             # TYPE rockstudy_chunk_runs_total counter\n\
             rockstudy_chunk_runs_total{{outcome=\"done\"}} {}\n\
             rockstudy_chunk_runs_total{{outcome=\"failed\"}} {}",
            m.chunks_done, m.chunks_failed
        );
        for s in [Status::Succeeded, Status::Failed, Status::Cancelled] {
            let name = s.as_str();
            let _ = writeln!(
                out,
                "# HELP rockstudy_studies_{name}_total Studies that ended {name} in this process.\n\
                 # TYPE rockstudy_studies_{name}_total counter\nrockstudy_studies_{name}_total {}",
                m.finished.get(name).copied().unwrap_or(0)
            );
        }
        let _ = writeln!(
            out,
            "# HELP rockstudy_requeued_on_start_total Studies requeued after an unclean stop.\n\
             # TYPE rockstudy_requeued_on_start_total counter\nrockstudy_requeued_on_start_total {}",
            m.requeued_on_start
        );
        let _ = writeln!(
            out,
            "# HELP rockstudy_retention_deleted_total Ended studies deleted by retention in this process, by rule.\n\
             # TYPE rockstudy_retention_deleted_total counter\n\
             rockstudy_retention_deleted_total{{reason=\"age\"}} {}\n\
             rockstudy_retention_deleted_total{{reason=\"bytes\"}} {}",
            m.retained_by_age, m.retained_by_bytes
        );
        if let Some(b) = m.stored_bytes {
            let _ = writeln!(
                out,
                "# HELP rockstudy_stored_bytes Bytes of specs, results and chunk tasks in the database (at the last retention pass).\n\
                 # TYPE rockstudy_stored_bytes gauge\nrockstudy_stored_bytes {b}"
            );
        }
        let _ = writeln!(
            out,
            "# HELP rockstudy_study_duration_seconds Wall time of finished runs.\n\
             # TYPE rockstudy_study_duration_seconds histogram"
        );
        let mut cumulative = 0;
        for (i, b) in BUCKETS.iter().enumerate() {
            cumulative += m.buckets[i];
            let _ = writeln!(
                out,
                "rockstudy_study_duration_seconds_bucket{{le=\"{b}\"}} {cumulative}"
            );
        }
        let _ = writeln!(
            out,
            "rockstudy_study_duration_seconds_bucket{{le=\"+Inf\"}} {}\n\
             rockstudy_study_duration_seconds_sum {}\n\
             rockstudy_study_duration_seconds_count {}",
            m.count, m.sum, m.count
        );
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_histogram_is_cumulative() {
        let m = Metrics::new();
        m.record_finished(Status::Succeeded, 0.02);
        m.record_finished(Status::Failed, 2.0);
        m.record_retention(&Retained {
            by_age: 2,
            by_bytes: 1,
            bytes_freed: 10,
            stored_bytes: 99,
        });
        let cluster = Cluster {
            nodes: vec![("alive", 3)],
            slots: 6,
            chunks: vec![("done".into(), 4)],
        };
        let text = m.render(&HashMap::new(), 2, &cluster);
        assert!(text.contains("rockstudy_nodes{state=\"alive\"} 3"));
        assert!(text.contains("rockstudy_nodes{state=\"lost\"} 0"));
        assert!(text.contains("rockstudy_chunks{status=\"done\"} 4"));
        assert!(text.contains("rockstudy_cluster_slots 6"));
        assert!(text.contains("rockstudy_study_duration_seconds_bucket{le=\"0.05\"} 1"));
        assert!(text.contains("rockstudy_study_duration_seconds_bucket{le=\"5\"} 2"));
        assert!(text.contains("rockstudy_study_duration_seconds_count 2"));
        assert!(text.contains("rockstudy_studies_failed_total 1"));
        assert!(text.contains("rockstudy_studies_cancelled_total 0"));
        assert!(text.contains("rockstudy_retention_deleted_total{reason=\"age\"} 2"));
        assert!(text.contains("rockstudy_retention_deleted_total{reason=\"bytes\"} 1"));
        assert!(text.contains("rockstudy_stored_bytes 99"));
    }
}
