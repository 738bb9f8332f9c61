//! RFC 9457 problem details (`application/problem+json`) for every error the API returns.

use axum::http::{header, HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};
use serde::Serialize;

use crate::error::FieldError;
use crate::service::store::{Status, StoreError};

pub const PROBLEM_JSON: &str = "application/problem+json";

/// Base of the `type` URIs; each problem kind has its own fragment.
const TYPE_BASE: &str = "https://rockstudy.dev/problems/";

/// RFC 9457 problem details.
#[derive(Debug, Clone, Serialize, schemars::JsonSchema)]
pub struct Problem {
    #[serde(rename = "type")]
    #[schemars(extend("format" = "uri"))]
    pub type_uri: String,
    pub title: String,
    pub status: u16,
    pub detail: String,
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub errors: Vec<FieldError>,
    /// In 409 answers of the result route, the study's status.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub study_status: Option<Status>,
}

/// Every way a request can fail.
#[derive(Debug, thiserror::Error)]
pub enum ApiError {
    #[error("the request body is not valid JSON: {0}")]
    BadJson(String),
    #[error("the spec is invalid")]
    Validation(Vec<FieldError>),
    #[error("query parameter `{field}`: {message}")]
    BadQuery { field: String, message: String },
    #[error("header `{field}`: {message}")]
    BadHeader { field: String, message: String },
    #[error("no study with id `{0}`")]
    StudyNotFound(String),
    #[error("id prefix `{prefix}` names more than one study ({matches}); give more of the id")]
    AmbiguousId { prefix: String, matches: String },
    #[error("no route {method} {path}")]
    RouteNotFound { method: String, path: String },
    #[error("method {0} is not allowed on this route")]
    MethodNotAllowed(String),
    #[error("the request body is larger than {limit} bytes")]
    PayloadTooLarge { limit: usize },
    #[error("content type must be application/json, got `{0}`")]
    UnsupportedMediaType(String),
    #[error("the queue is full ({limit} studies waiting); retry later")]
    QueueFull { limit: u64, retry_after_s: u64 },
    #[error("the study is {status}; its result exists only once it has succeeded")]
    NoResult { status: Status },
    #[error("this result has no table to give as CSV")]
    NoTable,
    #[error("Idempotency-Key `{0}` was used before with a different spec")]
    IdempotencyConflict(String),
    #[error("a valid bearer token is required (Authorization: Bearer <token>)")]
    Unauthorized,
    #[error("not acceptable: this resource is available as {0}")]
    NotAcceptable(&'static str),
    #[error("the request body did not arrive within {seconds} s")]
    RequestTimeout { seconds: f64 },
    #[error("this client has {limit} event streams open already; close one or retry later")]
    TooManyStreams { limit: usize },
    #[error("internal error")]
    Internal(String),
    /// The store cannot serve the request now (disk full, read-only, I/O error, database
    /// restarting or unreachable); nothing was changed. Retry after `Retry-After`.
    #[error("the database cannot serve this request now ({0}); nothing was changed, retry later")]
    Unavailable(String),
    /// `/readyz`: the node should get no traffic now.
    #[error("not ready: {0}")]
    NotReady(String),
}

/// Seconds a client is told to wait after a 503.
pub const UNAVAILABLE_RETRY_AFTER_S: u64 = 2;

/// A storage fault that may pass (see [`StoreError::is_transient`]) is a 503; anything
/// else is a 500, logged with its cause.
impl From<StoreError> for ApiError {
    fn from(e: StoreError) -> Self {
        if e.is_transient() {
            ApiError::Unavailable(e.to_string())
        } else {
            ApiError::Internal(e.to_string())
        }
    }
}

impl ApiError {
    fn parts(&self) -> (StatusCode, &'static str, &'static str) {
        use ApiError::*;
        match self {
            BadJson(_) => (StatusCode::BAD_REQUEST, "bad-json", "Malformed JSON"),
            Validation(_) => (
                StatusCode::UNPROCESSABLE_ENTITY,
                "invalid-spec",
                "Invalid study spec",
            ),
            BadQuery { .. } => (
                StatusCode::BAD_REQUEST,
                "bad-query",
                "Invalid query parameter",
            ),
            BadHeader { .. } => (StatusCode::BAD_REQUEST, "bad-header", "Invalid header"),
            RequestTimeout { .. } => (
                StatusCode::REQUEST_TIMEOUT,
                "request-timeout",
                "Request body too slow",
            ),
            TooManyStreams { .. } => (
                StatusCode::TOO_MANY_REQUESTS,
                "too-many-streams",
                "Too many event streams",
            ),
            StudyNotFound(_) => (StatusCode::NOT_FOUND, "study-not-found", "Study not found"),
            AmbiguousId { .. } => (StatusCode::CONFLICT, "ambiguous-id", "Ambiguous id prefix"),
            RouteNotFound { .. } => (StatusCode::NOT_FOUND, "route-not-found", "No such route"),
            MethodNotAllowed(_) => (
                StatusCode::METHOD_NOT_ALLOWED,
                "method-not-allowed",
                "Method not allowed",
            ),
            PayloadTooLarge { .. } => (
                StatusCode::PAYLOAD_TOO_LARGE,
                "payload-too-large",
                "Request body too large",
            ),
            UnsupportedMediaType(_) => (
                StatusCode::UNSUPPORTED_MEDIA_TYPE,
                "unsupported-media-type",
                "Unsupported media type",
            ),
            QueueFull { .. } => (StatusCode::TOO_MANY_REQUESTS, "queue-full", "Queue full"),
            NoResult { .. } => (StatusCode::CONFLICT, "no-result", "Result not available"),
            NoTable => (StatusCode::NOT_ACCEPTABLE, "no-table", "No tabular result"),
            IdempotencyConflict(_) => (
                StatusCode::UNPROCESSABLE_ENTITY,
                "idempotency-conflict",
                "Idempotency key reused",
            ),
            Unauthorized => (StatusCode::UNAUTHORIZED, "unauthorized", "Unauthorized"),
            NotAcceptable(_) => (
                StatusCode::NOT_ACCEPTABLE,
                "not-acceptable",
                "Not acceptable",
            ),
            Internal(_) => (
                StatusCode::INTERNAL_SERVER_ERROR,
                "internal",
                "Internal server error",
            ),
            Unavailable(_) => (
                StatusCode::SERVICE_UNAVAILABLE,
                "unavailable",
                "Service unavailable",
            ),
            NotReady(_) => (StatusCode::SERVICE_UNAVAILABLE, "not-ready", "Not ready"),
        }
    }

    fn field_errors(&self) -> Vec<FieldError> {
        match self {
            ApiError::Validation(errors) => errors.clone(),
            ApiError::BadJson(msg) => vec![FieldError::new("", msg.clone())],
            ApiError::BadQuery { field, message } | ApiError::BadHeader { field, message } => {
                vec![FieldError::new(field.clone(), message.clone())]
            }
            ApiError::PayloadTooLarge { limit } => vec![FieldError::new(
                "",
                format!("body must be at most {limit} bytes"),
            )],
            ApiError::UnsupportedMediaType(_) => vec![FieldError::new(
                "Content-Type",
                "must be application/json".to_string(),
            )],
            ApiError::AmbiguousId { .. } => vec![FieldError::new(
                "id",
                "matches more than one study; give at least 8 characters that only one id starts with",
            )],
            ApiError::IdempotencyConflict(_) => vec![FieldError::new(
                "Idempotency-Key",
                "reused with a different spec".to_string(),
            )],
            _ => vec![],
        }
    }

    pub fn problem(&self) -> Problem {
        let (status, slug, title) = self.parts();
        let detail = match self {
            ApiError::Validation(errors) => errors
                .iter()
                .map(|e| {
                    if e.field.is_empty() {
                        e.message.clone()
                    } else {
                        format!("{}: {}", e.field, e.message)
                    }
                })
                .collect::<Vec<_>>()
                .join("; "),
            other => other.to_string(),
        };
        Problem {
            type_uri: format!("{TYPE_BASE}{slug}"),
            title: title.to_string(),
            status: status.as_u16(),
            detail,
            errors: self.field_errors(),
            study_status: match self {
                ApiError::NoResult { status } => Some(*status),
                _ => None,
            },
        }
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        match &self {
            ApiError::Internal(e) => tracing::error!(cause = %e, "internal error"),
            ApiError::Unavailable(e) => tracing::warn!(cause = %e, "database unavailable"),
            ApiError::NotReady(e) => tracing::warn!(cause = %e, "not ready"),
            _ => {}
        }
        let problem = self.problem();
        let status =
            StatusCode::from_u16(problem.status).unwrap_or(StatusCode::INTERNAL_SERVER_ERROR);
        let body = serde_json::to_vec(&problem).unwrap_or_default();
        let mut resp = (
            status,
            [(header::CONTENT_TYPE, HeaderValue::from_static(PROBLEM_JSON))],
            body,
        )
            .into_response();
        let retry_after = match &self {
            ApiError::QueueFull { retry_after_s, .. } => Some(*retry_after_s),
            ApiError::Unavailable(_) | ApiError::NotReady(_) | ApiError::TooManyStreams { .. } => {
                Some(UNAVAILABLE_RETRY_AFTER_S)
            }
            _ => None,
        };
        if let Some(s) = retry_after {
            resp.headers_mut()
                .insert(header::RETRY_AFTER, HeaderValue::from(s));
        }
        if let ApiError::Unauthorized = self {
            resp.headers_mut().insert(
                header::WWW_AUTHENTICATE,
                HeaderValue::from_static("Bearer realm=\"rockstudy\""),
            );
        }
        resp
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_validation_problem_lists_its_fields() {
        let p = ApiError::Validation(vec![FieldError::new("vehicle.m_c", "must be > 0")]).problem();
        assert_eq!(
            ApiError::BadHeader {
                field: "Idempotency-Key".into(),
                message: "must be 1 to 255 characters".into()
            }
            .problem()
            .detail,
            "header `Idempotency-Key`: must be 1 to 255 characters"
        );
        assert_eq!(p.status, 422);
        assert_eq!(p.errors[0].field, "vehicle.m_c");
        assert!(p.detail.contains("vehicle.m_c"));
        let v = serde_json::to_value(&p).unwrap();
        assert!(v["type"].as_str().unwrap().ends_with("invalid-spec"));
    }
}
