//! In-process counters and the study duration histogram, rendered in the Prometheus text
//! format (0.0.4, by `prometheus-client`) together with the per-state counts of the
//! database.

use std::collections::HashMap;
use std::sync::Mutex;

use prometheus_client::collector::Collector;
use prometheus_client::encoding::{DescriptorEncoder, EncodeMetric};
use prometheus_client::metrics::counter::{ConstCounter, Counter};
use prometheus_client::metrics::gauge::ConstGauge;
use prometheus_client::metrics::histogram::Histogram;
use prometheus_client::registry::Registry;

use strum::VariantArray;

use crate::service::store::{ChunkStatus, NodeState, Retained, Status};

/// The `Content-Type` of [`Metrics::render`]'s text.
pub const CONTENT_TYPE: &str = prometheus_client::encoding::prometheus_text::CONTENT_TYPE;

/// Upper bounds of the duration histogram buckets [s].
const BUCKETS: [f64; 12] = [
    0.01, 0.05, 0.1, 0.5, 1.0, 5.0, 10.0, 30.0, 60.0, 300.0, 1800.0, 3600.0,
];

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

/// Metrics of this process. The counters and the histogram are `prometheus-client`'s
/// (shared handles: a render reads them as they are).
#[derive(Debug)]
pub struct Metrics {
    duration: Histogram,
    succeeded: Counter,
    failed: Counter,
    cancelled: Counter,
    requeued_on_start: Counter,
    chunks_done: Counter,
    chunks_failed: Counter,
    retained_by_age: Counter,
    retained_by_bytes: Counter,
    /// Bytes kept in the database as of the last retention pass.
    stored_bytes: Mutex<Option<u64>>,
}

impl Default for Metrics {
    fn default() -> Self {
        Self {
            duration: Histogram::new(BUCKETS),
            succeeded: Counter::default(),
            failed: Counter::default(),
            cancelled: Counter::default(),
            requeued_on_start: Counter::default(),
            chunks_done: Counter::default(),
            chunks_failed: Counter::default(),
            retained_by_age: Counter::default(),
            retained_by_bytes: Counter::default(),
            stored_bytes: Mutex::new(None),
        }
    }
}

impl Metrics {
    pub fn new() -> Self {
        Self::default()
    }

    fn ended(&self, status: Status) -> Option<&Counter> {
        match status {
            Status::Succeeded => Some(&self.succeeded),
            Status::Failed => Some(&self.failed),
            Status::Cancelled => Some(&self.cancelled),
            Status::Queued | Status::Running => None,
        }
    }

    /// A run ended with `status` after `seconds` of wall time.
    pub fn record_finished(&self, status: Status, seconds: f64) {
        self.duration.observe(seconds);
        if let Some(c) = self.ended(status) {
            c.inc();
        }
    }

    /// A study ended without running (cancelled while queued): counted, not timed.
    pub fn record_ended_unrun(&self, status: Status) {
        if let Some(c) = self.ended(status) {
            c.inc();
        }
    }

    /// A chunk run of this process ended (done or failed).
    pub fn record_chunk(&self, done: bool) {
        if done {
            self.chunks_done.inc();
        } else {
            self.chunks_failed.inc();
        }
    }

    /// A retention pass ran.
    pub fn record_retention(&self, r: &Retained) {
        self.retained_by_age.inc_by(r.by_age);
        self.retained_by_bytes.inc_by(r.by_bytes);
        if let Ok(mut b) = self.stored_bytes.lock() {
            *b = Some(r.stored_bytes);
        }
    }

    pub fn record_requeued(&self, n: u64) {
        self.requeued_on_start.inc_by(n);
    }

    /// Prometheus text exposition format (version 0.0.4).
    pub fn render(
        &self,
        counts: &HashMap<Status, i64>,
        workers: usize,
        cluster: &Cluster,
    ) -> String {
        let get = |s: Status| counts.get(&s).copied().unwrap_or(0);
        let scrape = Scrape {
            studies: Status::ALL.iter().map(|s| (s.as_str(), get(*s))).collect(),
            workers: i64::try_from(workers).unwrap_or(i64::MAX),
            cluster: cluster.clone(),
            duration: self.duration.clone(),
            chunk_runs: [
                ("done", self.chunks_done.get()),
                ("failed", self.chunks_failed.get()),
            ],
            ended: [
                ("succeeded", self.succeeded.get()),
                ("failed", self.failed.get()),
                ("cancelled", self.cancelled.get()),
            ],
            requeued_on_start: self.requeued_on_start.get(),
            retained: [
                ("age", self.retained_by_age.get()),
                ("bytes", self.retained_by_bytes.get()),
            ],
            stored_bytes: self.stored_bytes.lock().ok().and_then(|b| *b),
        };
        let mut registry = Registry::default();
        registry.register_collector(Box::new(scrape));
        let mut out = String::new();
        // Writing into a String cannot fail.
        let _ = prometheus_client::encoding::prometheus_text::encode(&mut out, &registry);
        out
    }
}

/// One scrape: the values of the moment, written in a fixed order (a `Family` would
/// write its label sets in hash order).
#[derive(Debug)]
struct Scrape {
    studies: Vec<(&'static str, i64)>,
    workers: i64,
    cluster: Cluster,
    duration: Histogram,
    chunk_runs: [(&'static str, u64); 2],
    ended: [(&'static str, u64); 3],
    requeued_on_start: u64,
    retained: [(&'static str, u64); 2],
    stored_bytes: Option<u64>,
}

/// Write one metric `name` without labels.
fn single(
    encoder: &mut DescriptorEncoder,
    name: &str,
    help: &str,
    metric: &impl EncodeMetric,
) -> Result<(), std::fmt::Error> {
    let e = encoder.encode_descriptor(name, help, None, metric.metric_type())?;
    metric.encode(e)
}

/// Write one metric `name` with one sample per value of its label `label`, in order.
fn labelled<M: EncodeMetric>(
    encoder: &mut DescriptorEncoder,
    name: &str,
    help: &str,
    label: &str,
    samples: impl IntoIterator<Item = (String, M)>,
    metric_type: prometheus_client::metrics::MetricType,
) -> Result<(), std::fmt::Error> {
    let mut e = encoder.encode_descriptor(name, help, None, metric_type)?;
    for (value, metric) in samples {
        let labels = [(label, value.as_str())];
        metric.encode(e.encode_family(&labels)?)?;
    }
    Ok(())
}

impl Collector for Scrape {
    fn encode(&self, mut encoder: DescriptorEncoder) -> Result<(), std::fmt::Error> {
        use prometheus_client::metrics::MetricType::{Counter as C, Gauge as G};
        let by = |rows: &[(String, i64)], key: &str| {
            rows.iter().find(|(s, _)| s == key).map_or(0, |(_, n)| *n)
        };
        let e = &mut encoder;
        let studies = |s: &str| {
            self.studies
                .iter()
                .find(|(n, _)| *n == s)
                .map_or(0, |(_, n)| *n)
        };
        single(
            e,
            "rockstudy_queue_depth",
            "Studies waiting to run.",
            &ConstGauge::new(studies("queued")),
        )?;
        single(
            e,
            "rockstudy_running",
            "Studies running now.",
            &ConstGauge::new(studies("running")),
        )?;
        single(
            e,
            "rockstudy_workers",
            "Studies that may run at the same time.",
            &ConstGauge::new(self.workers),
        )?;
        labelled(
            e,
            "rockstudy_studies",
            "Studies in the database by status.",
            "status",
            self.studies
                .iter()
                .map(|(s, n)| (s.to_string(), ConstGauge::new(*n))),
            G,
        )?;
        let nodes: Vec<(String, i64)> = self
            .cluster
            .nodes
            .iter()
            .map(|(s, n)| (s.to_string(), *n))
            .collect();
        labelled(
            e,
            "rockstudy_nodes",
            "Nodes heard from in the last day, by state.",
            "state",
            NodeState::VARIANTS.iter().map(|s| {
                (
                    s.as_str().to_string(),
                    ConstGauge::new(by(&nodes, s.as_str())),
                )
            }),
            G,
        )?;
        single(
            e,
            "rockstudy_cluster_slots",
            "Compute slots of the alive nodes.",
            &ConstGauge::new(self.cluster.slots),
        )?;
        labelled(
            e,
            "rockstudy_chunks",
            "Chunks of fanned-out studies in the database, by status.",
            "status",
            ChunkStatus::VARIANTS.iter().map(|s| {
                let s = s.as_str();
                (s.to_string(), ConstGauge::new(by(&self.cluster.chunks, s)))
            }),
            G,
        )?;
        labelled(
            e,
            "rockstudy_chunk_runs",
            "Chunk runs that ended in this process, by outcome.",
            "outcome",
            self.chunk_runs
                .map(|(o, n)| (o.to_string(), ConstCounter::new(n))),
            C,
        )?;
        for (name, n) in self.ended {
            single(
                e,
                &format!("rockstudy_studies_{name}"),
                &format!("Studies that ended {name} in this process."),
                &ConstCounter::new(n),
            )?;
        }
        single(
            e,
            "rockstudy_requeued_on_start",
            "Studies requeued after an unclean stop.",
            &ConstCounter::new(self.requeued_on_start),
        )?;
        labelled(
            e,
            "rockstudy_retention_deleted",
            "Ended studies deleted by retention in this process, by rule.",
            "reason",
            self.retained
                .map(|(r, n)| (r.to_string(), ConstCounter::new(n))),
            C,
        )?;
        if let Some(b) = self.stored_bytes {
            single(
                e,
                "rockstudy_stored_bytes",
                "Bytes of specs, results and chunk tasks in the database (at the last retention pass).",
                &ConstGauge::new(i64::try_from(b).unwrap_or(i64::MAX)),
            )?;
        }
        single(
            e,
            "rockstudy_study_duration_seconds",
            "Wall time of finished runs.",
            &self.duration,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Metrics after one succeeded and one failed study and a retention pass, and a cluster.
    fn recorded() -> (Metrics, Cluster) {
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
        (m, cluster)
    }

    #[test]
    fn the_histogram_is_cumulative() {
        let (m, cluster) = recorded();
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

    /// The text is what the hand-written renderer wrote before `prometheus-client` took
    /// it over, byte for byte: same names, order, help texts and number formats.
    #[test]
    fn the_exposition_is_unchanged() {
        let (m, cluster) = recorded();
        let expected = "\
             # HELP rockstudy_queue_depth Studies waiting to run.\n\
             # TYPE rockstudy_queue_depth gauge\n\
             rockstudy_queue_depth 0\n\
             # HELP rockstudy_running Studies running now.\n\
             # TYPE rockstudy_running gauge\n\
             rockstudy_running 0\n\
             # HELP rockstudy_workers Studies that may run at the same time.\n\
             # TYPE rockstudy_workers gauge\n\
             rockstudy_workers 2\n\
             # HELP rockstudy_studies Studies in the database by status.\n\
             # TYPE rockstudy_studies gauge\n\
             rockstudy_studies{status=\"queued\"} 0\n\
             rockstudy_studies{status=\"running\"} 0\n\
             rockstudy_studies{status=\"succeeded\"} 0\n\
             rockstudy_studies{status=\"failed\"} 0\n\
             rockstudy_studies{status=\"cancelled\"} 0\n\
             # HELP rockstudy_nodes Nodes heard from in the last day, by state.\n\
             # TYPE rockstudy_nodes gauge\n\
             rockstudy_nodes{state=\"alive\"} 3\n\
             rockstudy_nodes{state=\"lost\"} 0\n\
             rockstudy_nodes{state=\"stopped\"} 0\n\
             # HELP rockstudy_cluster_slots Compute slots of the alive nodes.\n\
             # TYPE rockstudy_cluster_slots gauge\n\
             rockstudy_cluster_slots 6\n\
             # HELP rockstudy_chunks Chunks of fanned-out studies in the database, by status.\n\
             # TYPE rockstudy_chunks gauge\n\
             rockstudy_chunks{status=\"queued\"} 0\n\
             rockstudy_chunks{status=\"running\"} 0\n\
             rockstudy_chunks{status=\"done\"} 4\n\
             rockstudy_chunks{status=\"failed\"} 0\n\
             rockstudy_chunks{status=\"cancelled\"} 0\n\
             # HELP rockstudy_chunk_runs_total Chunk runs that ended in this process, by outcome.\n\
             # TYPE rockstudy_chunk_runs_total counter\n\
             rockstudy_chunk_runs_total{outcome=\"done\"} 0\n\
             rockstudy_chunk_runs_total{outcome=\"failed\"} 0\n\
             # HELP rockstudy_studies_succeeded_total Studies that ended succeeded in this process.\n\
             # TYPE rockstudy_studies_succeeded_total counter\n\
             rockstudy_studies_succeeded_total 1\n\
             # HELP rockstudy_studies_failed_total Studies that ended failed in this process.\n\
             # TYPE rockstudy_studies_failed_total counter\n\
             rockstudy_studies_failed_total 1\n\
             # HELP rockstudy_studies_cancelled_total Studies that ended cancelled in this process.\n\
             # TYPE rockstudy_studies_cancelled_total counter\n\
             rockstudy_studies_cancelled_total 0\n\
             # HELP rockstudy_requeued_on_start_total Studies requeued after an unclean stop.\n\
             # TYPE rockstudy_requeued_on_start_total counter\n\
             rockstudy_requeued_on_start_total 0\n\
             # HELP rockstudy_retention_deleted_total Ended studies deleted by retention in this process, by rule.\n\
             # TYPE rockstudy_retention_deleted_total counter\n\
             rockstudy_retention_deleted_total{reason=\"age\"} 2\n\
             rockstudy_retention_deleted_total{reason=\"bytes\"} 1\n\
             # HELP rockstudy_stored_bytes Bytes of specs, results and chunk tasks in the database (at the last retention pass).\n\
             # TYPE rockstudy_stored_bytes gauge\n\
             rockstudy_stored_bytes 99\n\
             # HELP rockstudy_study_duration_seconds Wall time of finished runs.\n\
             # TYPE rockstudy_study_duration_seconds histogram\n\
             rockstudy_study_duration_seconds_bucket{le=\"0.01\"} 0\n\
             rockstudy_study_duration_seconds_bucket{le=\"0.05\"} 1\n\
             rockstudy_study_duration_seconds_bucket{le=\"0.1\"} 1\n\
             rockstudy_study_duration_seconds_bucket{le=\"0.5\"} 1\n\
             rockstudy_study_duration_seconds_bucket{le=\"1\"} 1\n\
             rockstudy_study_duration_seconds_bucket{le=\"5\"} 2\n\
             rockstudy_study_duration_seconds_bucket{le=\"10\"} 2\n\
             rockstudy_study_duration_seconds_bucket{le=\"30\"} 2\n\
             rockstudy_study_duration_seconds_bucket{le=\"60\"} 2\n\
             rockstudy_study_duration_seconds_bucket{le=\"300\"} 2\n\
             rockstudy_study_duration_seconds_bucket{le=\"1800\"} 2\n\
             rockstudy_study_duration_seconds_bucket{le=\"3600\"} 2\n\
             rockstudy_study_duration_seconds_bucket{le=\"+Inf\"} 2\n\
             rockstudy_study_duration_seconds_sum 2.02\n\
             rockstudy_study_duration_seconds_count 2\n";
        assert_eq!(m.render(&HashMap::new(), 2, &cluster), expected);
    }
}
