//! Submitting, listing, reading, cancelling and deleting studies.

use std::collections::HashMap;

use axum::body::Body;
use axum::extract::rejection::QueryRejection;
use axum::extract::{Path, Query, State};
use axum::http::{header, HeaderMap, HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::Json;
use futures::StreamExt;
use serde::Serialize;
use serde_json::Value;

use crate::error::FieldError;
use crate::service::bus::Change;
use crate::service::problem::ApiError;
use crate::service::store::{
    Inserted, ListFilter, NewStudy, Status, StoreError, StudyRow, QUICK_MAX_SIMULATIONS,
};
use crate::service::worker::StopReason;
use crate::service::AppState;
use crate::StudySpec;

/// Seconds a client is told to wait when the queue is full.
const RETRY_AFTER_S: u64 = 5;
const DEFAULT_PAGE: i64 = 50;
const MAX_PAGE: i64 = 500;
const MAX_IDEMPOTENCY_KEY: usize = 255;
const DRAIN_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(5);

/// Simulations done of the study's total.
#[derive(Debug, Serialize, schemars::JsonSchema)]
pub struct Progress {
    #[schemars(range(min = 0))]
    pub done: i64,
    #[schemars(range(min = 0))]
    pub total: i64,
    /// A running optimization's best design so far (optimize studies, once the first
    /// objective call is done; kept after the end; omitted for other studies).
    #[serde(skip_serializing_if = "Option::is_none")]
    #[schemars(with = "Option<rockstudy_core::study::Interim>")]
    pub best: Option<Value>,
}

/// Where the study's resources are.
#[derive(Debug, Serialize, schemars::JsonSchema)]
pub struct Links {
    #[serde(rename = "self")]
    pub self_: String,
    pub result: String,
    pub events: String,
    pub cancel: String,
    pub chunks: String,
}

impl Links {
    pub fn for_id(id: &str) -> Self {
        let base = format!("/v1/studies/{id}");
        Self {
            result: format!("{base}/result"),
            events: format!("{base}/events"),
            cancel: format!("{base}/cancel"),
            chunks: format!("{base}/chunks"),
            self_: base,
        }
    }
}

/// A study as the API shows it.
#[derive(Debug, Serialize, schemars::JsonSchema)]
#[schemars(rename = "Study")]
pub struct StudyView {
    #[schemars(schema_with = "crate::service::openapi::schema::uuid")]
    pub id: String,
    #[schemars(schema_with = "crate::service::openapi::schema::kind")]
    pub kind: String,
    /// Labels: `name` (≤ 200 characters), `tags` (≤ 20 of ≤ 40), `notes` (≤ 10 000).
    #[schemars(length(max = 200))]
    pub name: Option<String>,
    #[schemars(length(max = 20), inner(length(min = 1, max = 40)))]
    pub tags: Vec<String>,
    #[schemars(length(max = 10000))]
    pub notes: Option<String>,
    pub status: Status,
    pub progress: Progress,
    /// Runs started (reruns after a crash count).
    pub attempts: i64,
    /// Why the study failed (`time limit: ...`, numerical failure, gave up after N
    /// attempts...).
    pub error: Option<String>,
    pub cancel_requested: bool,
    #[schemars(schema_with = "crate::service::openapi::schema::date_time")]
    pub created_at: String,
    #[schemars(schema_with = "crate::service::openapi::schema::date_time_or_null")]
    pub started_at: Option<String>,
    #[schemars(schema_with = "crate::service::openapi::schema::date_time_or_null")]
    pub finished_at: Option<String>,
    /// Id of the node coordinating the study (the last one once it has ended); see GET
    /// /v1/nodes.
    pub node: Option<String>,
    /// The spec as submitted (single study only).
    #[serde(skip_serializing_if = "Option::is_none")]
    #[schemars(schema_with = "crate::service::openapi::schema::study_spec")]
    pub spec: Option<Value>,
    pub links: Links,
    /// The study's SVG plots (single study only; listed from the spec, served once it has
    /// succeeded; see docs/DASHBOARD.md).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub plots: Option<Vec<crate::service::plots::PlotLink>>,
    /// Which downloads the study offers (single study only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub downloads: Option<crate::service::downloads::Downloads>,
}

impl StudyView {
    pub fn from_row(row: StudyRow, with_spec: bool) -> Result<Self, ApiError> {
        let status = row.status;
        let spec = if with_spec {
            Some(
                serde_json::from_str(&row.spec)
                    .map_err(|e| ApiError::Internal(format!("stored spec: {e}")))?,
            )
        } else {
            None
        };
        let plots = spec
            .as_ref()
            .map(|s| crate::service::plots::links_for(&row.id, s));
        let downloads = spec.as_ref().map(crate::service::downloads::for_spec);
        let meta = row.meta();
        Ok(Self {
            plots,
            downloads,
            name: meta.name,
            tags: meta.tags,
            notes: meta.notes,
            links: Links::for_id(&row.id),
            id: row.id,
            kind: row.kind,
            status,
            progress: Progress {
                done: row.progress_done,
                total: row.progress_total,
                best: row
                    .progress_best
                    .as_deref()
                    .and_then(|b| serde_json::from_str(b).ok()),
            },
            attempts: row.attempts,
            error: row.error,
            cancel_requested: row.cancel_requested,
            created_at: row.created_at,
            started_at: row.started_at,
            finished_at: row.finished_at,
            node: row.node_id,
            spec,
        })
    }
}

/// Body of 202 Accepted.
#[derive(Debug, Serialize, schemars::JsonSchema)]
pub struct Accepted {
    #[schemars(schema_with = "crate::service::openapi::schema::uuid")]
    pub id: String,
    pub status: Status,
    pub links: Links,
}

pub use crate::service::lookup::{find, parse_id, resolve_id};

fn is_json_content_type(headers: &HeaderMap) -> Result<(), ApiError> {
    let value = headers
        .get(header::CONTENT_TYPE)
        .map(|v| String::from_utf8_lossy(v.as_bytes()).to_string())
        .unwrap_or_default();
    let mime = value
        .split(';')
        .next()
        .unwrap_or("")
        .trim()
        .to_ascii_lowercase();
    if mime == "application/json" || (mime.starts_with("application/") && mime.ends_with("+json")) {
        Ok(())
    } else {
        Err(ApiError::UnsupportedMediaType(if value.is_empty() {
            "(none)".into()
        } else {
            value
        }))
    }
}

fn idempotency_key(headers: &HeaderMap) -> Result<Option<String>, ApiError> {
    let Some(v) = headers.get("idempotency-key") else {
        return Ok(None);
    };
    let bad = |message: &str| ApiError::BadHeader {
        field: "Idempotency-Key".into(),
        message: message.into(),
    };
    let s = v
        .to_str()
        .map_err(|_| bad("must be visible ASCII characters"))?
        .trim();
    if s.is_empty() || s.len() > MAX_IDEMPOTENCY_KEY {
        return Err(bad("must be 1 to 255 characters"));
    }
    Ok(Some(s.to_string()))
}

/// Past the limit, a body is still read (and dropped) up to this size, so the client
/// gets its 413 instead of a connection reset; larger ones are cut off at once.
fn drain_cap(limit: usize) -> usize {
    limit.saturating_mul(8).max(8 << 20)
}

/// Read at most `limit` bytes of the body, all of it within `timeout` (a client that
/// trickles its body holds a connection and a task: 408 past it).
async fn read_body(
    body: Body,
    limit: usize,
    timeout: std::time::Duration,
) -> Result<Vec<u8>, ApiError> {
    tokio::time::timeout(timeout, read_body_inner(body, limit))
        .await
        .map_err(|_| ApiError::RequestTimeout {
            seconds: timeout.as_secs_f64(),
        })?
}

async fn read_body_inner(body: Body, limit: usize) -> Result<Vec<u8>, ApiError> {
    let mut stream = body.into_data_stream();
    let mut buf = Vec::new();
    let mut seen = 0usize;
    while let Some(chunk) = stream.next().await {
        let chunk = chunk.map_err(|e| ApiError::BadJson(format!("cannot read the body: {e}")))?;
        seen = seen.saturating_add(chunk.len());
        if seen > limit {
            let cap = drain_cap(limit);
            while seen <= cap {
                match tokio::time::timeout(DRAIN_TIMEOUT, stream.next()).await {
                    Ok(Some(Ok(c))) => seen = seen.saturating_add(c.len()),
                    _ => break,
                }
            }
            return Err(ApiError::PayloadTooLarge { limit });
        }
        buf.extend_from_slice(&chunk);
    }
    Ok(buf)
}

/// A storage error while submitting: always a 503 (nothing was stored; the client may
/// retry, best with its Idempotency-Key), never a 500 and never a 202. An error that is
/// not a storage fault is logged with its cause.
fn submit_failed(e: StoreError) -> ApiError {
    if !e.is_transient() {
        tracing::error!(cause = %e, "submission failed on a database error that is not a storage fault");
    }
    ApiError::Unavailable(e.to_string())
}

/// POST /v1/studies — 202 only once the study is committed.
pub async fn create(
    State(state): State<AppState>,
    headers: HeaderMap,
    body: Body,
) -> Result<Response, ApiError> {
    let limit = state.settings.body_limit_bytes;
    let declared = headers
        .get(header::CONTENT_LENGTH)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.parse::<u64>().ok());
    if declared.is_some_and(|n| n > drain_cap(limit) as u64) {
        return Err(ApiError::PayloadTooLarge { limit });
    }
    is_json_content_type(&headers)?;
    let key = idempotency_key(&headers)?;
    let bytes = read_body(body, limit, state.settings.http.body_timeout).await?;
    let mut value: Value =
        serde_json::from_slice(&bytes).map_err(|e| ApiError::BadJson(e.to_string()))?;
    // Name, tags and notes are labels, not spec: taken out before the spec is parsed
    // (which rejects unknown keys); every error of both is reported at once.
    let meta = crate::service::meta::split_metadata(&mut value);
    let spec = StudySpec::from_value(value.clone());
    let (meta, spec) = match (meta, spec) {
        (Ok(m), Ok(s)) => (m, s),
        (m, s) => {
            let mut errors = m.err().unwrap_or_default();
            if let Err(e) = s {
                errors.extend(e.fields().iter().cloned());
            }
            return Err(ApiError::Validation(errors));
        }
    };
    let total = spec.total_simulations();
    let max = state.settings.max_simulations;
    if total > max {
        return Err(ApiError::Validation(vec![FieldError::new(
            spec.size_field(),
            format!(
                "the study needs {total} simulations; this service runs at most {max} per study"
            ),
        )]));
    }
    // The document as submitted (it passed validation, so the worker parses it again).
    let new = NewStudy {
        kind: spec.kind().to_string(),
        spec: value,
        total,
        idempotency_key: key.clone(),
        quick: total <= QUICK_MAX_SIMULATIONS,
        meta,
    };
    let inserted = state
        .store
        .insert(new, state.settings.queue_limit)
        .await
        .map_err(submit_failed)?;
    let (row, replayed) = match inserted {
        Inserted::Created(row) => {
            state.wake.notify_one();
            state.bus.updated(&row);
            tracing::info!(study = %row.id, kind = %row.kind, to = "queued", "study state change");
            (row, false)
        }
        Inserted::Existing(row) => {
            // The same study, however it was written (`15` or `15.0`, key order, defaults
            // spelled out or not): compare the parsed specs, not the texts.
            let same = serde_json::from_str::<Value>(&row.spec)
                .ok()
                .and_then(|v| StudySpec::from_value(v).ok())
                .is_some_and(|stored| stored == spec);
            if !same {
                return Err(ApiError::IdempotencyConflict(key.unwrap_or_default()));
            }
            (row, true)
        }
        Inserted::QueueFull => {
            return Err(ApiError::QueueFull {
                limit: state.settings.queue_limit,
                retry_after_s: RETRY_AFTER_S,
            })
        }
    };
    let status = row.status;
    let links = Links::for_id(&row.id);
    let location = HeaderValue::from_str(&links.self_)
        .map_err(|e| ApiError::Internal(format!("location header: {e}")))?;
    let mut resp = (
        StatusCode::ACCEPTED,
        [(header::LOCATION, location)],
        Json(Accepted {
            id: row.id,
            status,
            links,
        }),
    )
        .into_response();
    if replayed {
        resp.headers_mut()
            .insert("idempotent-replayed", HeaderValue::from_static("true"));
    }
    Ok(resp)
}

/// Page of the list endpoint.
#[derive(Debug, Serialize, schemars::JsonSchema)]
#[schemars(rename = "StudyPage")]
pub struct Page {
    pub items: Vec<StudyView>,
    pub next_cursor: Option<String>,
}

/// GET /v1/studies?status=&kind=&name=&tag=&limit=&cursor=
pub async fn list(
    State(state): State<AppState>,
    query: Result<Query<HashMap<String, String>>, QueryRejection>,
) -> Result<Json<Page>, ApiError> {
    let Query(q) = query.map_err(|e| ApiError::BadQuery {
        field: "query".into(),
        message: e.body_text(),
    })?;
    let bad = |field: &str, message: String| ApiError::BadQuery {
        field: field.into(),
        message,
    };
    let status = match q.get("status") {
        Some(s) => Some(s.parse::<Status>().map_err(|m| bad("status", m))?),
        None => None,
    };
    let kind = match q.get("kind") {
        Some(k) if crate::study::KINDS.contains(&k.as_str()) => Some(k.clone()),
        Some(k) => {
            return Err(bad(
                "kind",
                format!(
                    "unknown kind `{k}`; one of {}",
                    crate::study::KINDS.join(", ")
                ),
            ))
        }
        None => None,
    };
    let limit = match q.get("limit") {
        Some(l) => match l.parse::<i64>() {
            Ok(n) if (1..=MAX_PAGE).contains(&n) => n,
            _ => {
                return Err(bad(
                    "limit",
                    format!("must be an integer between 1 and {MAX_PAGE}, got `{l}`"),
                ))
            }
        },
        None => DEFAULT_PAGE,
    };
    let before_seq = match q.get("cursor") {
        Some(c) => Some(
            c.parse::<i64>()
                .ok()
                .filter(|n| *n > 0)
                .ok_or_else(|| bad("cursor", format!("not a cursor of this service: `{c}`")))?,
        ),
        None => None,
    };
    let text_filter = |field: &str, max: usize| -> Result<Option<String>, ApiError> {
        match q.get(field) {
            Some(v) if v.chars().count() > max => Err(bad(
                field,
                format!(
                    "must be at most {max} characters, got {}",
                    v.chars().count()
                ),
            )),
            Some(v) if v.trim().is_empty() => Ok(None),
            Some(v) => Ok(Some(v.trim().to_string())),
            None => Ok(None),
        }
    };
    let filter = ListFilter {
        status,
        kind,
        before_seq,
        name: text_filter("name", crate::service::meta::MAX_NAME)?,
        tag: text_filter("tag", crate::service::meta::MAX_TAG)?,
        limit: limit + 1,
    };
    let mut rows = state.store.list(&filter).await?;
    let next_cursor = if rows.len() as i64 > limit {
        rows.truncate(limit as usize);
        rows.last().map(|r| r.seq.to_string())
    } else {
        None
    };
    let items = rows
        .into_iter()
        .map(|r| StudyView::from_row(r, false))
        .collect::<Result<Vec<_>, _>>()?;
    Ok(Json(Page { items, next_cursor }))
}

/// GET /v1/studies/{id}
pub async fn get_one(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Json<StudyView>, ApiError> {
    let row = find(&state, &id).await?;
    Ok(Json(StudyView::from_row(row, true)?))
}

/// POST /v1/studies/{id}/cancel — 202 with the study; queued studies end at once, a
/// running one stops within a second; cancelling a finished study changes nothing.
pub async fn cancel(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Response, ApiError> {
    let id = resolve_id(&state, &id).await?;
    let (row, ended_queued) = state
        .store
        .request_cancel(&id)
        .await?
        .ok_or_else(|| ApiError::StudyNotFound(id.clone()))?;
    if row.status == Status::Running {
        state.running.stop(&id, StopReason::User);
    } else if ended_queued {
        state.bus.updated(&row);
        state.metrics.record_ended_unrun(Status::Cancelled);
        tracing::info!(study = %id, kind = %row.kind, from = "queued", to = "cancelled", "study state change");
    }
    Ok((StatusCode::ACCEPTED, Json(StudyView::from_row(row, false)?)).into_response())
}

/// DELETE /v1/studies/{id} — 204; a running study is stopped first.
pub async fn delete(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<StatusCode, ApiError> {
    let id = resolve_id(&state, &id).await?;
    state.running.stop(&id, StopReason::User);
    if state.store.delete(&id).await? {
        state.reads.forget(&id);
        state.bus.publish(Change::Deleted(id.clone()));
        tracing::info!(study = %id, to = "deleted", "study state change");
        Ok(StatusCode::NO_CONTENT)
    } else {
        Err(ApiError::StudyNotFound(id))
    }
}

/// PATCH /v1/studies/{id} — a JSON merge-patch (RFC 7396) of the labels `name`, `tags`
/// and `notes` (`null` clears one); any other member is 422 naming it. 200 with the study.
pub async fn patch(
    State(state): State<AppState>,
    Path(id): Path<String>,
    headers: HeaderMap,
    body: Body,
) -> Result<Json<StudyView>, ApiError> {
    is_json_content_type(&headers)?;
    let id = resolve_id(&state, &id).await?;
    let bytes = read_body(
        body,
        state.settings.body_limit_bytes,
        state.settings.http.body_timeout,
    )
    .await?;
    let value: Value =
        serde_json::from_slice(&bytes).map_err(|e| ApiError::BadJson(e.to_string()))?;
    let patch = crate::service::meta::parse_patch(&value).map_err(ApiError::Validation)?;
    let row = state
        .store
        .get(&id)
        .await?
        .ok_or_else(|| ApiError::StudyNotFound(id.clone()))?;
    let meta = patch.apply(row.meta());
    let row = state
        .store
        .set_meta(&id, &meta)
        .await?
        .ok_or(ApiError::StudyNotFound(id))?;
    state.bus.updated(&row);
    Ok(Json(StudyView::from_row(row, true)?))
}
