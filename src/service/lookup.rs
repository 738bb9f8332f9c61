//! Looking a study and its stored result up for a handler, outside `routes` so that
//! handlers living elsewhere (`plots`) need not import from `routes`, which imports them.
//! `routes::studies` and `routes::results` re-export them.

use uuid::Uuid;

use crate::service::problem::ApiError;
use crate::service::store::{Status, StudyRow};
use crate::service::AppState;

/// Ids are UUIDs; anything else cannot name a study.
pub fn parse_id(id: &str) -> Result<String, ApiError> {
    Uuid::parse_str(id)
        .map(|u| u.to_string())
        .map_err(|_| ApiError::StudyNotFound(id.to_string()))
}

/// Look a study up or 404.
pub async fn find(state: &AppState, id: &str) -> Result<StudyRow, ApiError> {
    let id = parse_id(id)?;
    state
        .store
        .get(&id)
        .await?
        .ok_or(ApiError::StudyNotFound(id))
}

/// The stored result of a succeeded study (409-style `NoResult` otherwise).
pub async fn succeeded_result(state: &AppState, row: &StudyRow) -> Result<String, ApiError> {
    let status = row.status()?;
    if status != Status::Succeeded {
        return Err(ApiError::NoResult { status });
    }
    state
        .store
        .result(&row.id)
        .await?
        .ok_or_else(|| ApiError::Internal(format!("study {} has no stored result", row.id)))
}

/// The stored spec of a study, decoded (it was validated when it was accepted).
pub fn stored_spec(row: &StudyRow) -> Result<crate::StudySpec, ApiError> {
    serde_json::from_str::<serde_json::Value>(&row.spec)
        .map_err(|e| e.to_string())
        .and_then(|v| crate::StudySpec::parse(v).map_err(|e| e.to_string()))
        .map_err(|e| ApiError::Internal(format!("study {}: stored spec: {e}", row.id)))
}
