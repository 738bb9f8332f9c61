//! GET /v1/studies/{id}/result — JSON, or the tabular part as CSV.

use std::collections::HashMap;
use std::sync::Arc;

use axum::body::Bytes;
use axum::extract::rejection::QueryRejection;
use axum::extract::{Path, Query, State};
use axum::http::{header, HeaderMap, HeaderValue};
use axum::response::{IntoResponse, Response};

use crate::service::problem::ApiError;
use crate::service::reads::{pieces, Artifact, Table};
use crate::service::routes::studies::find;
use crate::service::store::Status;
use crate::service::AppState;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Format {
    Json,
    Csv,
}

fn format(q: &HashMap<String, String>, headers: &HeaderMap) -> Result<Format, ApiError> {
    match q.get("format").map(|s| s.as_str()) {
        Some("csv") => return Ok(Format::Csv),
        Some("json") => return Ok(Format::Json),
        Some(other) => {
            return Err(ApiError::BadQuery {
                field: "format".into(),
                message: format!("must be json or csv, got `{other}`"),
            })
        }
        None => {}
    }
    let accept = headers
        .get(header::ACCEPT)
        .and_then(|v| v.to_str().ok())
        .unwrap_or("");
    negotiate(accept).ok_or(ApiError::NotAcceptable("application/json or text/csv"))
}

/// Content negotiation (RFC 9110 §12.5.1) between JSON and CSV: each media range's
/// quality, the most specific range deciding for each type (`text/csv` over `text/*`
/// over `*/*`); the higher quality wins, JSON on a tie. No `Accept` means JSON.
fn negotiate(accept: &str) -> Option<Format> {
    if accept.trim().is_empty() {
        return Some(Format::Json);
    }
    // (specificity, quality) of the most specific range matching each type.
    let mut json: Option<(u8, f64)> = None;
    let mut csv: Option<(u8, f64)> = None;
    for range in accept.split(',') {
        let mut parts = range.split(';');
        let media = parts.next().unwrap_or("").trim().to_ascii_lowercase();
        let q = parts
            .filter_map(|p| p.trim().strip_prefix("q=").or(p.trim().strip_prefix("Q=")))
            .find_map(|v| v.trim().parse::<f64>().ok())
            .filter(|q| q.is_finite())
            .unwrap_or(1.0)
            .clamp(0.0, 1.0);
        let (ty, sub) = media.split_once('/').unwrap_or((media.as_str(), ""));
        let matches = |t: &str, s: &str| -> Option<u8> {
            match (ty, sub) {
                ("*", "*") => Some(0),
                (a, "*") if a == t => Some(1),
                (a, b) if a == t && (b == s || (s == "json" && b.ends_with("+json"))) => Some(2),
                _ => None,
            }
        };
        for (slot, t, s) in [
            (&mut json, "application", "json"),
            (&mut csv, "text", "csv"),
        ] {
            if let Some(spec) = matches(t, s) {
                if slot.is_none_or(|(have, _)| spec > have) {
                    *slot = Some((spec, q));
                }
            }
        }
    }
    let qj = json.map_or(0.0, |(_, q)| q);
    let qc = csv.map_or(0.0, |(_, q)| q);
    if qj <= 0.0 && qc <= 0.0 {
        None
    } else if qc > qj {
        Some(Format::Csv)
    } else {
        Some(Format::Json)
    }
}

pub use crate::service::lookup::succeeded_result;

/// GET /v1/studies/{id}/result — the stored JSON (sent in pieces under a heavy-read
/// permit), or its table as CSV (decoded once, cached when it fits, streamed row by
/// row). See `service::reads`.
pub async fn result(
    State(state): State<AppState>,
    Path(id): Path<String>,
    headers: HeaderMap,
    query: Result<Query<HashMap<String, String>>, QueryRejection>,
) -> Result<Response, ApiError> {
    let Query(q) = query.map_err(|e| ApiError::BadQuery {
        field: "query".into(),
        message: e.body_text(),
    })?;
    let fmt = format(&q, &headers)?;
    let row = find(&state, &id).await?;
    let status = row.status;
    if status != Status::Succeeded {
        return Err(ApiError::NoResult { status });
    }
    match fmt {
        Format::Json => {
            let permit = state.reads.permit().await?;
            let body = succeeded_result(&state, &row).await?;
            let len = body.len();
            let mut resp = pieces(Bytes::from(body), Some(permit)).into_response();
            let h = resp.headers_mut();
            h.insert(
                header::CONTENT_TYPE,
                HeaderValue::from_static("application/json"),
            );
            h.insert(header::CONTENT_LENGTH, HeaderValue::from(len));
            // Shown in the browser; saved under `{name or kind}-{short id}.json`.
            let file = crate::service::downloads::filename(
                row.name.as_deref(),
                &row.kind,
                &row.id,
                "json",
            );
            if let Ok(v) = HeaderValue::from_str(&format!("inline; filename=\"{file}\"")) {
                h.insert(header::CONTENT_DISPOSITION, v);
            }
            Ok(resp)
        }
        Format::Csv => {
            let spec = crate::service::lookup::stored_spec(&row)?;
            if !spec.has_table() {
                return Err(ApiError::NoTable);
            }
            let (table, permit) = state
                .reads
                .get_or_make(&row.id, "csv", || async {
                    let body = succeeded_result(&state, &row).await?;
                    let table = tokio::task::spawn_blocking(move || Table::decode(&body, &spec))
                        .await
                        .map_err(|e| ApiError::Internal(format!("csv task: {e}")))?
                        .map_err(|e| ApiError::Internal(format!("stored result: {e}")))?
                        .ok_or(ApiError::NoTable)?;
                    Ok(Artifact::Table(Arc::new(table)))
                })
                .await?;
            let Artifact::Table(table) = table else {
                return Err(ApiError::Internal("csv cache holds a plot".into()));
            };
            let mut resp = table.body(permit).into_response();
            let h = resp.headers_mut();
            h.insert(
                header::CONTENT_TYPE,
                HeaderValue::from_static("text/csv; charset=utf-8"),
            );
            let file =
                crate::service::downloads::filename(row.name.as_deref(), &row.kind, &row.id, "csv");
            if let Ok(v) = HeaderValue::from_str(&format!("attachment; filename=\"{file}\"")) {
                h.insert(header::CONTENT_DISPOSITION, v);
            }
            Ok(resp)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn content_negotiation_weighs_ranges_and_prefers_json_on_ties() {
        use Format::*;
        for (accept, want) in [
            ("", Some(Json)),
            ("*/*", Some(Json)),
            ("text/*", Some(Csv)),
            ("text/csv", Some(Csv)),
            ("TEXT/CSV; charset=utf-8", Some(Csv)),
            ("application/json", Some(Json)),
            ("application/problem+json", Some(Json)),
            ("application/*", Some(Json)),
            ("text/csv, application/json", Some(Json)),
            ("text/csv, application/json;q=0.5", Some(Csv)),
            ("text/*;q=0.9, */*;q=0.1", Some(Csv)),
            ("*/*, text/csv;q=0", Some(Json)),
            ("text/csv;q=0, application/json;q=0", None),
            ("image/png", None),
            ("text/html", None),
            ("text/html, */*;q=0.8", Some(Json)),
        ] {
            assert_eq!(negotiate(accept), want, "Accept: {accept}");
        }
    }
}
