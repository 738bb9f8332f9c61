//! The retention task of `rockstudy serve`: at start and every `--retain-check-s`, ended
//! studies older than `--retain-days` go, then the oldest ended studies while the
//! database keeps more than `--retain-bytes` (see `store::retention`). Counted in
//! `/metrics` (`rockstudy_retention_deleted_total`, `rockstudy_stored_bytes`).

use std::sync::Arc;
use std::time::Duration;

use chrono::{SecondsFormat, Utc};
use tokio::sync::watch;

use crate::service::config::Retention;
use crate::service::metrics::Metrics;
use crate::service::store::{now_ms, Store};

/// Node rows are kept at least this long (the API lists the last day's nodes).
const NODE_MIN_AGE: Duration = Duration::from_secs(7 * 86_400);

/// Run retention passes until shutdown.
pub async fn run(
    store: Store,
    cfg: Retention,
    metrics: Arc<Metrics>,
    mut shutdown: watch::Receiver<bool>,
) {
    loop {
        pass(&store, &cfg, &metrics).await;
        tokio::select! {
            _ = tokio::time::sleep(cfg.every) => {}
            r = shutdown.changed() => {
                if r.is_err() || *shutdown.borrow() {
                    return;
                }
            }
        }
    }
}

/// One pass; failures are logged and retried at the next pass.
pub async fn pass(store: &Store, cfg: &Retention, metrics: &Metrics) {
    let cutoff = cfg.max_age.and_then(|age| {
        let age = chrono::Duration::from_std(age).ok()?;
        Some((Utc::now() - age).to_rfc3339_opts(SecondsFormat::Millis, true))
    });
    let node_age = cfg.max_age.unwrap_or(NODE_MIN_AGE).max(NODE_MIN_AGE);
    let node_cutoff = now_ms() - i64::try_from(node_age.as_millis()).unwrap_or(i64::MAX / 2);
    match store
        .apply_retention(cutoff.as_deref(), cfg.max_bytes, Some(node_cutoff))
        .await
    {
        Ok(r) => {
            metrics.record_retention(&r);
            if r.by_age + r.by_bytes > 0 {
                tracing::info!(
                    by_age = r.by_age,
                    by_bytes = r.by_bytes,
                    bytes_freed = r.bytes_freed,
                    stored_bytes = r.stored_bytes,
                    "retention deleted ended studies"
                );
            }
        }
        Err(e) => tracing::warn!(error = %e, "retention pass failed; retrying at the next one"),
    }
}
