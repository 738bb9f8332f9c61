//! The node registry: every `serve` and `worker` process registers itself at start and
//! heartbeats; `GET /v1/nodes` and `/metrics` read it.

use serde::Serialize;
use sqlx::FromRow;

use super::{now, now_ms, reader, writer, Store, StoreError};

/// What a node says about itself at start.
#[derive(Debug, Clone)]
pub struct NodeInfo {
    pub id: String,
    pub name: String,
    pub host: String,
    pub pid: u32,
    /// `api`, `worker` or `api+worker`.
    pub role: String,
    /// Compute slots (chunks run at the same time); 0 for a pure API node.
    pub slots: usize,
    pub version: String,
}

/// One row of `nodes` with the work the node holds now.
#[derive(Debug, Clone, FromRow, Serialize, schemars::JsonSchema)]
pub struct NodeRow {
    #[schemars(schema_with = "crate::service::openapi::schema::uuid")]
    pub id: String,
    /// --node-name, or host:pid.
    pub name: String,
    pub host: String,
    pub pid: i64,
    #[schemars(extend("enum" = ["api", "worker", "api+worker"]))]
    pub role: String,
    /// Compute slots (chunks run at the same time).
    #[schemars(range(min = 0))]
    pub slots: i64,
    pub version: String,
    #[schemars(schema_with = "crate::service::openapi::schema::date_time")]
    pub started_at: String,
    #[serde(skip)]
    pub heartbeat_ms: i64,
    #[schemars(schema_with = "crate::service::openapi::schema::date_time_or_null")]
    pub stopped_at: Option<String>,
    /// Studies this node coordinates now.
    #[sqlx(skip)]
    pub studies: Vec<String>,
    /// Chunks this node runs now, as `study/batch/index`.
    #[sqlx(skip)]
    pub chunks: Vec<String>,
}

impl Store {
    pub async fn register_node(&self, n: &NodeInfo) -> Result<(), StoreError> {
        writer!(self, |db| {
            sqlx::query(
            "INSERT INTO nodes (id, name, host, pid, role, slots, version, started_at, heartbeat_ms) \
             VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9)",
        )
        .bind(&n.id)
        .bind(&n.name)
        .bind(&n.host)
        .bind(i64::from(n.pid))
        .bind(&n.role)
        .bind(i64::try_from(n.slots).unwrap_or(i64::MAX))
        .bind(&n.version)
        .bind(now())
        .bind(now_ms())
        .execute(db)
        .await?
        .rows_affected()
        });
        Ok(())
    }

    /// Record that node `id` is alive now; returns the time written [Unix ms].
    pub async fn node_heartbeat(&self, id: &str) -> Result<i64, StoreError> {
        let t = now_ms();
        writer!(self, |db| sqlx::query(
            "UPDATE nodes SET heartbeat_ms = $1 WHERE id = $2"
        )
        .bind(t)
        .bind(id)
        .execute(db)
        .await?
        .rows_affected());
        Ok(t)
    }

    /// The last heartbeat of node `id` as a reader sees it (what every other node sees),
    /// and whether it stopped; `None` for an unknown node.
    pub async fn node_heartbeat_seen(&self, id: &str) -> Result<Option<(i64, bool)>, StoreError> {
        let row: Option<(i64, Option<String>)> = reader!(self, |db| sqlx::query_as(
            "SELECT heartbeat_ms, stopped_at FROM nodes WHERE id = $1"
        )
        .bind(id)
        .fetch_optional(db)
        .await?);
        Ok(row.map(|(ms, stopped)| (ms, stopped.is_some())))
    }

    pub async fn node_stopped(&self, id: &str) -> Result<(), StoreError> {
        writer!(self, |db| sqlx::query(
            "UPDATE nodes SET stopped_at = $1, heartbeat_ms = $2 WHERE id = $3"
        )
        .bind(now())
        .bind(now_ms())
        .bind(id)
        .execute(db)
        .await?
        .rows_affected());
        Ok(())
    }

    /// Compute slots of the nodes alive now (heartbeat within `lease`, not stopped).
    pub async fn alive_slots(&self, lease: std::time::Duration) -> Result<u64, StoreError> {
        let since = now_ms() - i64::try_from(lease.as_millis()).unwrap_or(i64::MAX / 2);
        let (n,): (i64,) = reader!(self, |db| sqlx::query_as(
            "SELECT CAST(COALESCE(SUM(slots), 0) AS BIGINT) FROM nodes \
             WHERE stopped_at IS NULL AND heartbeat_ms >= $1"
        )
        .bind(since)
        .fetch_one(db)
        .await?);
        Ok(u64::try_from(n).unwrap_or(0))
    }

    /// Nodes heard from since `since_ms`, newest first, with the work each holds.
    pub async fn nodes(&self, since_ms: i64) -> Result<Vec<NodeRow>, StoreError> {
        let mut rows: Vec<NodeRow> = reader!(self, |db| {
            sqlx::query_as(
            "SELECT id, name, host, pid, role, slots, version, started_at, heartbeat_ms, stopped_at \
             FROM nodes WHERE heartbeat_ms >= $1 ORDER BY started_at DESC, id",
        )
        .bind(since_ms)
        .fetch_all(db)
        .await?
        });
        let studies: Vec<(String, String)> = reader!(self, |db| sqlx::query_as(
            "SELECT node_id, id FROM studies WHERE status = 'running' AND node_id IS NOT NULL \
             ORDER BY seq",
        )
        .fetch_all(db)
        .await?);
        let chunks: Vec<(String, String, i64, i64)> = reader!(self, |db| sqlx::query_as(
            "SELECT node_id, study_id, batch, idx FROM chunks \
             WHERE status = 'running' AND node_id IS NOT NULL ORDER BY seq",
        )
        .fetch_all(db)
        .await?);
        for r in &mut rows {
            r.studies = studies
                .iter()
                .filter(|(n, _)| *n == r.id)
                .map(|(_, s)| s.clone())
                .collect();
            r.chunks = chunks
                .iter()
                .filter(|(n, ..)| *n == r.id)
                .map(|(_, s, b, i)| format!("{s}/{b}/{i}"))
                .collect();
        }
        Ok(rows)
    }
}

/// Liveness of a node; its names come from `strum` (and serde, in the same spelling).
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    Serialize,
    strum::IntoStaticStr,
    strum::VariantArray,
    schemars::JsonSchema,
)]
#[serde(rename_all = "lowercase")]
#[schemars(description = "Liveness of a node.")]
#[strum(serialize_all = "lowercase")]
pub enum NodeState {
    Alive,
    Lost,
    Stopped,
}

impl NodeState {
    pub fn as_str(self) -> &'static str {
        self.into()
    }
}
