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

/// Fewest characters of an id prefix that names a study.
pub const MIN_PREFIX: usize = 8;

/// A full id, or a prefix of one (at least [`MIN_PREFIX`] hex digits, dashes where the
/// id has them, any case) in the canonical lowercase form; `None` otherwise.
fn prefix_of(id: &str) -> Option<String> {
    let p = id.to_ascii_lowercase();
    let ok = p.len() >= MIN_PREFIX
        && p.len() < 36
        && p.char_indices().all(|(i, c)| {
            if matches!(i, 8 | 13 | 18 | 23) {
                c == '-'
            } else {
                c.is_ascii_hexdigit()
            }
        });
    ok.then_some(p)
}

/// The full id a path segment names: a UUID, or a unique prefix of one (404 when no id
/// starts with it, 409 when several do).
pub async fn resolve_id(state: &AppState, id: &str) -> Result<String, ApiError> {
    if let Ok(u) = Uuid::parse_str(id) {
        return Ok(u.to_string());
    }
    let prefix = prefix_of(id).ok_or_else(|| ApiError::StudyNotFound(id.to_string()))?;
    let mut ids = state.store.ids_with_prefix(&prefix, 3).await?;
    match ids.len() {
        0 => Err(ApiError::StudyNotFound(id.to_string())),
        1 => Ok(ids.remove(0)),
        _ => Err(ApiError::AmbiguousId {
            prefix: id.to_string(),
            matches: ids
                .iter()
                .take(2)
                .map(String::as_str)
                .collect::<Vec<_>>()
                .join(", ")
                + if ids.len() > 2 { ", …" } else { "" },
        }),
    }
}

/// Look a study up (by its id or a unique prefix of it) or 404.
pub async fn find(state: &AppState, id: &str) -> Result<StudyRow, ApiError> {
    let id = resolve_id(state, id).await?;
    state
        .store
        .get(&id)
        .await?
        .ok_or(ApiError::StudyNotFound(id))
}

/// The stored result of a succeeded study (409-style `NoResult` otherwise).
pub async fn succeeded_result(state: &AppState, row: &StudyRow) -> Result<String, ApiError> {
    let status = row.status;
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
