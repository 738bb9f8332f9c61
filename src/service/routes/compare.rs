//! Comparing studies: `GET /v1/compare?ids=A,B[,…]` (inputs, key numbers, verdicts and
//! the spec leaves that differ) and the overlay plots
//! `GET /v1/compare/plots/{name}.svg?ids=…`.

use std::collections::HashMap;

use axum::extract::rejection::QueryRejection;
use axum::extract::{Path, Query, State};
use axum::http::{header, HeaderValue};
use axum::response::{IntoResponse, Response};
use axum::Json;
use serde::Serialize;
use serde_json::Value;

use crate::service::lookup::{find, succeeded_result};
use crate::service::plots::compare::{names_for, render_overlay, title_of};
use crate::service::plots::PlotLink;
use crate::service::problem::ApiError;
use crate::service::reads::decode_for_plot;
use crate::service::routes::summary::{
    differences, summarize, without_time_series, Difference, Summary,
};
use crate::service::store::{Status, StudyRow};
use crate::service::AppState;

/// Most studies in one comparison.
pub const MAX_COMPARE: usize = 8;

/// The rows of the studies `?ids=` names (ids or unique prefixes, comma-separated,
/// `min` to [`MAX_COMPARE`] distinct studies), in the order given.
pub async fn rows_of(
    state: &AppState,
    query: Result<Query<HashMap<String, String>>, QueryRejection>,
    min: usize,
) -> Result<Vec<StudyRow>, ApiError> {
    let Query(q) = query.map_err(|e| ApiError::BadQuery {
        field: "query".into(),
        message: e.body_text(),
    })?;
    let bad = |message: String| ApiError::BadQuery {
        field: "ids".into(),
        message,
    };
    let raw = q.get("ids").map(String::as_str).unwrap_or("");
    let ids: Vec<&str> = raw
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .collect();
    if ids.len() < min || ids.len() > MAX_COMPARE {
        return Err(bad(format!(
            "must list {min} to {MAX_COMPARE} study ids (or unique prefixes of at least 8 characters), comma-separated; got {}",
            ids.len()
        )));
    }
    let mut rows: Vec<StudyRow> = Vec::new();
    for id in ids {
        let row = find(state, id).await?;
        if rows.iter().any(|r| r.id == row.id) {
            return Err(bad(format!("study {} is listed twice", row.id)));
        }
        rows.push(row);
    }
    Ok(rows)
}

/// `GET /v1/compare` answer.
#[derive(Debug, Serialize, schemars::JsonSchema)]
pub struct Comparison {
    #[schemars(schema_with = "crate::service::openapi::schema::uuids")]
    pub ids: Vec<String>,
    pub studies: Vec<Summary>,
    /// Every leaf of the effective specs that is not the same in all of them.
    pub differences: Vec<Difference>,
    /// The overlay plots these studies share (every study must have succeeded).
    pub plots: Vec<PlotLink>,
    pub links: CompareLinks,
}

/// Where the comparison and its report are.
#[derive(Debug, Serialize, schemars::JsonSchema)]
pub struct CompareLinks {
    #[serde(rename = "self")]
    pub self_: String,
    pub report: String,
}

/// The comparison of `rows`.
pub async fn comparison(state: &AppState, rows: &[StudyRow]) -> Result<Comparison, ApiError> {
    let mut studies = Vec::with_capacity(rows.len());
    for r in rows {
        studies.push(summarize(state, r).await?);
    }
    let inputs: Vec<&Value> = studies.iter().map(|s| &s.inputs).collect();
    let diffs = differences(&inputs);
    let ids: Vec<String> = rows.iter().map(|r| r.id.clone()).collect();
    let joined = ids.join(",");
    let all_succeeded = studies.iter().all(|s| s.status == Status::Succeeded);
    let plots = if all_succeeded {
        names_for(&inputs)
            .into_iter()
            .map(|n| PlotLink {
                name: n.to_string(),
                title: title_of(n).to_string(),
                url: format!("/v1/compare/plots/{n}.svg?ids={joined}"),
            })
            .collect()
    } else {
        Vec::new()
    };
    Ok(Comparison {
        links: CompareLinks {
            self_: format!("/v1/compare?ids={joined}"),
            report: format!("/v1/compare/report?ids={joined}"),
        },
        ids,
        studies,
        differences: diffs,
        plots,
    })
}

/// GET /v1/compare?ids=A,B[,…]
pub async fn compare(
    State(state): State<AppState>,
    query: Result<Query<HashMap<String, String>>, QueryRejection>,
) -> Result<Json<Comparison>, ApiError> {
    let rows = rows_of(&state, query, 2).await?;
    Ok(Json(comparison(&state, &rows).await?))
}

/// `name` or `kind short-id` of a row.
pub fn label_of(row: &StudyRow) -> String {
    let short: String = row.id.chars().take(8).collect();
    match row.name.as_deref() {
        Some(n) => format!("{n} ({short})"),
        None => format!("{} {short}", row.kind),
    }
}

/// The SVG of overlay `name` of `rows` (which must all have succeeded).
pub async fn overlay_svg(
    state: &AppState,
    rows: &[StudyRow],
    name: &str,
) -> Result<String, ApiError> {
    let mut specs = Vec::new();
    for r in rows {
        specs.push(
            serde_json::from_str::<Value>(&r.spec)
                .map_err(|e| ApiError::Internal(format!("stored spec: {e}")))?,
        );
    }
    let refs: Vec<&Value> = specs.iter().collect();
    if !names_for(&refs).contains(&name) {
        let have = names_for(&refs);
        return Err(ApiError::BadQuery {
            field: "name".into(),
            message: format!(
                "no overlay `{name}` for these studies; they have: {}",
                if have.is_empty() {
                    "none (overlays need studies of one kind: all sweeps, or all runs)".into()
                } else {
                    have.join(", ")
                }
            ),
        });
    }
    for r in rows {
        let status = r.status;
        if status != Status::Succeeded {
            return Err(ApiError::NoResult { status });
        }
    }
    let _permit = state.reads.permit().await?;
    let mut series = Vec::new();
    for r in rows {
        let body = succeeded_result(state, r).await?;
        let n = name.to_string();
        let v = tokio::task::spawn_blocking(move || {
            if n == "rock_angle" {
                decode_for_plot(&n, &body)
            } else {
                without_time_series(&body)
            }
        })
        .await
        .map_err(|e| ApiError::Internal(format!("overlay task: {e}")))?
        .map_err(|e| ApiError::Internal(format!("stored result: {e}")))?;
        series.push((label_of(r), v));
    }
    let n = name.to_string();
    tokio::task::spawn_blocking(move || render_overlay(&n, &series))
        .await
        .map_err(|e| ApiError::Internal(format!("overlay task: {e}")))?
        .map_err(|e| ApiError::Internal(e.to_string()))
}

/// GET /v1/compare/plots/{name}.svg?ids=A,B[,…]
pub async fn compare_plot(
    State(state): State<AppState>,
    Path(file): Path<String>,
    query: Result<Query<HashMap<String, String>>, QueryRejection>,
) -> Result<Response, ApiError> {
    let rows = rows_of(&state, query, 2).await?;
    let name = file.strip_suffix(".svg").unwrap_or("");
    let svg = overlay_svg(&state, &rows, name).await?;
    let mut resp = svg.into_response();
    let h = resp.headers_mut();
    h.insert(
        header::CONTENT_TYPE,
        HeaderValue::from_static("image/svg+xml"),
    );
    h.insert(
        header::CACHE_CONTROL,
        HeaderValue::from_static("private, no-cache"),
    );
    Ok(resp)
}
