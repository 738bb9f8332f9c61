//! `GET /v1/studies/{id}/plots/{name}.svg`: look the study up, draw the plot once from the
//! stored result and keep it in the read cache.

use axum::extract::{Path, State};
use axum::http::{header, HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};
use serde_json::Value;

use super::catalog::names_for_spec;
use super::render::render_text;
use crate::error::FieldError;
use crate::service::lookup::{find, succeeded_result};
use crate::service::problem::{ApiError, Problem, PROBLEM_JSON};
use crate::service::reads::{pieces, Artifact};
use crate::service::AppState;

/// GET /v1/studies/{id}/plots/{name}.svg
pub async fn plot(
    State(state): State<AppState>,
    Path((id, file)): Path<(String, String)>,
) -> Result<Response, ApiError> {
    let row = find(&state, &id).await?;
    let name = file.strip_suffix(".svg").unwrap_or("");
    let spec: Value = serde_json::from_str(&row.spec)
        .map_err(|e| ApiError::Internal(format!("stored spec: {e}")))?;
    if !names_for_spec(&spec).contains(&name) {
        return Ok(plot_not_found(&row.kind, &file, &spec));
    }
    let status = row.status;
    if status != crate::service::store::Status::Succeeded {
        return Err(ApiError::NoResult { status });
    }
    // Drawn once from the stored result (its text decoded straight into the kind's typed
    // output, no `Value` tree) and kept in the read cache: a result never changes.
    let (svg, permit) = state
        .reads
        .get_or_make(&row.id, &format!("plot:{name}"), || async {
            let body = succeeded_result(&state, &row).await?;
            let name = name.to_string();
            let kind = row.kind.clone();
            let label = format!("{} study {}", row.kind, row.id);
            let svg = tokio::task::spawn_blocking(move || {
                render_text(&kind, &name, body)
                    .map(|svg| {
                        titled(
                            svg,
                            &format!("{label}: {}", super::catalog::title_of(&name)),
                        )
                    })
                    .map_err(|e| ApiError::Internal(e.to_string()))
            })
            .await
            .map_err(|e| ApiError::Internal(format!("plot task: {e}")))??;
            Ok(Artifact::Svg(svg.into()))
        })
        .await?;
    let Artifact::Svg(svg) = svg else {
        return Err(ApiError::Internal("plot cache holds a table".into()));
    };
    let len = svg.len();
    let mut resp = pieces(svg, permit).into_response();
    let h = resp.headers_mut();
    h.insert(
        header::CONTENT_TYPE,
        HeaderValue::from_static("image/svg+xml"),
    );
    h.insert(
        header::CACHE_CONTROL,
        HeaderValue::from_static("private, max-age=3600"),
    );
    h.insert(header::CONTENT_LENGTH, HeaderValue::from(len));
    Ok(resp)
}

/// The SVG with a `<title>` naming the study, so a saved or embedded file says what it
/// shows.
pub fn titled(svg: String, title: &str) -> String {
    let Some(open) = svg.find("<svg") else {
        return svg;
    };
    let Some(end) = svg[open..].find('>') else {
        return svg;
    };
    let at = open + end + 1;
    let esc = title
        .replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;");
    format!("{}\n<title>{esc}</title>{}", &svg[..at], &svg[at..])
}

/// 404 problem+json naming the plots the study does have.
fn plot_not_found(kind: &str, file: &str, spec: &Value) -> Response {
    let names = names_for_spec(spec);
    let problem = Problem {
        type_uri: "https://rockstudy.dev/problems/plot-not-found".into(),
        title: "Plot not found".into(),
        status: 404,
        detail: format!(
            "a {kind} study has no plot `{file}`; it has: {}",
            names
                .iter()
                .map(|n| format!("{n}.svg"))
                .collect::<Vec<_>>()
                .join(", ")
        ),
        errors: vec![FieldError::new("name", "unknown plot name")],
        study_status: None,
    };
    (
        StatusCode::NOT_FOUND,
        [(header::CONTENT_TYPE, PROBLEM_JSON)],
        serde_json::to_string(&problem).unwrap_or_default(),
    )
        .into_response()
}
