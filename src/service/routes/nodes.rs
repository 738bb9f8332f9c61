//! The cluster: GET /v1/nodes (who is alive and what each holds) and
//! GET /v1/studies/{id}/chunks (how a fanned-out study is split and where it ran).

use axum::extract::{Path, State};
use axum::Json;
use chrono::{DateTime, SecondsFormat, Utc};
use serde::Serialize;

use crate::service::problem::ApiError;
use crate::service::routes::studies::find;
use crate::service::store::{now_ms, ChunkInfo, NodeRow, NodeState};
use crate::service::AppState;

/// Nodes not heard from for this long are no longer listed [ms].
const FORGET_MS: i64 = 24 * 3600 * 1000;

/// A node as the API shows it.
#[derive(Debug, Serialize, schemars::JsonSchema)]
#[schemars(rename = "Node")]
pub struct NodeView {
    #[serde(flatten)]
    pub node: NodeRow,
    /// `alive` (heartbeat within a lease), `lost` (silent longer: its work is taken over
    /// when the leases expire) or `stopped` (shut down cleanly).
    pub state: NodeState,
    #[schemars(schema_with = "crate::service::openapi::schema::date_time")]
    pub last_heartbeat: String,
}

#[derive(Debug, Serialize, schemars::JsonSchema)]
#[schemars(rename = "NodeList", description = "The nodes of the cluster.")]
pub struct Nodes {
    pub nodes: Vec<NodeView>,
}

fn rfc3339(ms: i64) -> String {
    DateTime::<Utc>::from_timestamp_millis(ms)
        .unwrap_or_default()
        .to_rfc3339_opts(SecondsFormat::Millis, true)
}

/// Liveness of a node from its last heartbeat.
pub fn node_state(row: &NodeRow, now: i64, lease_ms: i64) -> NodeState {
    if row.stopped_at.is_some() {
        NodeState::Stopped
    } else if now - row.heartbeat_ms <= lease_ms {
        NodeState::Alive
    } else {
        NodeState::Lost
    }
}

/// GET /v1/nodes — nodes heard from in the last day, newest first.
pub async fn nodes(State(state): State<AppState>) -> Result<Json<Nodes>, ApiError> {
    let now = now_ms();
    let lease = i64::try_from(state.settings.node.lease.as_millis()).unwrap_or(i64::MAX);
    let rows = state.store.nodes(now - FORGET_MS).await?;
    let nodes = rows
        .into_iter()
        .map(|node| NodeView {
            state: node_state(&node, now, lease),
            last_heartbeat: rfc3339(node.heartbeat_ms),
            node,
        })
        .collect();
    Ok(Json(Nodes { nodes }))
}

#[derive(Debug, Serialize, schemars::JsonSchema)]
#[schemars(
    rename = "ChunkList",
    description = "A study's chunks in plan order (batch, index)."
)]
pub struct Chunks {
    #[schemars(schema_with = "crate::service::openapi::schema::uuid")]
    pub study: String,
    pub chunks: Vec<ChunkView>,
}

/// A chunk of a study's plan.
#[derive(Debug, Serialize, schemars::JsonSchema)]
#[schemars(rename = "Chunk")]
pub struct ChunkView {
    #[serde(flatten)]
    pub chunk: ChunkInfo,
    /// Lease deadline of a running chunk.
    #[schemars(schema_with = "crate::service::openapi::schema::date_time_or_null")]
    pub lease_expires_at: Option<String>,
}

/// GET /v1/studies/{id}/chunks — the study's chunks in plan order (batch, index).
pub async fn chunks(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Json<Chunks>, ApiError> {
    let row = find(&state, &id).await?;
    let chunks = state
        .store
        .chunks_of(&row.id)
        .await?
        .into_iter()
        .map(|chunk| ChunkView {
            lease_expires_at: chunk.lease_expires_ms.map(rfc3339),
            chunk,
        })
        .collect();
    Ok(Json(Chunks {
        study: row.id,
        chunks,
    }))
}
