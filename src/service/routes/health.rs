//! Health, readiness, metrics and the OpenAPI document.

use axum::extract::State;
use axum::http::header;
use axum::response::IntoResponse;
use axum::Json;
use serde_json::{json, Value};

use crate::service::metrics::Cluster;
use crate::service::openapi;
use crate::service::problem::ApiError;
use crate::service::routes::nodes::node_state;
use crate::service::store::{now_ms, NodeState};
use crate::service::AppState;

/// GET /healthz — the process is up.
pub async fn healthz() -> Json<Value> {
    Json(json!({ "status": "ok" }))
}

/// GET /readyz — the node can take work: the database answers, takes a write (this
/// node's heartbeat), and the write is visible to readers, as it is to every other node.
/// Not ready (503) while the disk is full or read-only, the database is unreachable, or
/// writes are not committed (the node would show `lost`), and while shutting down.
pub async fn readyz(State(state): State<AppState>) -> Result<Json<Value>, ApiError> {
    if *state.shutdown.borrow() {
        return Err(ApiError::NotReady("shutting down".into()));
    }
    state
        .store
        .ping()
        .await
        .map_err(|e| ApiError::NotReady(format!("the database does not answer: {e}")))?;
    let written = state
        .store
        .node_heartbeat(&state.node.id)
        .await
        .map_err(|e| ApiError::NotReady(format!("the database takes no writes: {e}")))?;
    match state.store.node_heartbeat_seen(&state.node.id).await {
        Ok(Some((seen, false))) if seen >= written => Ok(Json(json!({ "status": "ready" }))),
        Ok(Some((_, true))) => Err(ApiError::NotReady("this node has stopped".into())),
        Ok(_) => Err(ApiError::NotReady(
            "this node's heartbeat is not visible in the database (it shows as lost): \
             writes are not being committed"
                .into(),
        )),
        Err(e) => Err(ApiError::NotReady(format!(
            "cannot read this node's heartbeat: {e}"
        ))),
    }
}

/// GET /metrics — Prometheus text format.
pub async fn metrics(State(state): State<AppState>) -> Result<impl IntoResponse, ApiError> {
    let counts = state.store.counts().await?;
    let now = now_ms();
    let lease = i64::try_from(state.settings.node.lease.as_millis()).unwrap_or(i64::MAX);
    let mut cluster = Cluster {
        chunks: state.store.chunk_counts().await?,
        ..Cluster::default()
    };
    for n in state.store.nodes(now - 24 * 3600 * 1000).await? {
        let st = node_state(&n, now, lease);
        if st == NodeState::Alive {
            cluster.slots += n.slots;
        }
        match cluster.nodes.iter_mut().find(|(s, _)| *s == st.as_str()) {
            Some((_, c)) => *c += 1,
            None => cluster.nodes.push((st.as_str(), 1)),
        }
    }
    let text = state
        .metrics
        .render(&counts, state.settings.node.workers, &cluster);
    Ok((
        [(header::CONTENT_TYPE, crate::service::metrics::CONTENT_TYPE)],
        text,
    ))
}

/// GET /openapi.json — the generated OpenAPI document (openapi/openapi.json).
pub async fn openapi() -> Result<Json<Value>, ApiError> {
    openapi::document()
        .map(|v| Json(v.clone()))
        .map_err(|e| ApiError::Internal(e.to_string()))
}
