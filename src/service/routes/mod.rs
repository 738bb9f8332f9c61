//! The router: one module per endpoint group.

pub mod catalog;
pub mod compare;
pub mod events;
pub mod health;
pub mod nodes;
pub mod report;
pub mod results;
pub mod studies;
pub mod summary;

use axum::http::{header, HeaderName, HeaderValue, Method, Uri};
use axum::routing::{get, post};
use axum::{middleware, Router};
use tower_http::cors::{AllowOrigin, CorsLayer};

use crate::service::problem::ApiError;
use crate::service::telemetry;
use crate::service::AppState;
use crate::service::{auth, dashboard, plots};

/// Every (method, path template) the router serves; the OpenAPI document must list each
/// (tested both ways).
pub const ROUTES: &[(&str, &str)] = &[
    ("POST", "/v1/studies"),
    ("GET", "/v1/studies"),
    ("GET", "/v1/studies/{id}"),
    ("DELETE", "/v1/studies/{id}"),
    ("PATCH", "/v1/studies/{id}"),
    ("GET", "/v1/events"),
    ("GET", "/v1/studies/{id}/report"),
    ("GET", "/v1/compare"),
    ("GET", "/v1/compare/plots/{name}.svg"),
    ("GET", "/v1/compare/report"),
    ("GET", "/v1/studies/{id}/result"),
    ("GET", "/v1/studies/{id}/events"),
    ("POST", "/v1/studies/{id}/cancel"),
    ("GET", "/v1/vehicles/default"),
    ("GET", "/v1/vehicles/{preset}"),
    ("GET", "/v1/examples"),
    ("GET", "/healthz"),
    ("GET", "/readyz"),
    ("GET", "/metrics"),
    ("GET", "/openapi.json"),
    ("GET", "/v1/studies/{id}/plots/{name}.svg"),
    ("GET", "/v1/nodes"),
    ("GET", "/v1/studies/{id}/chunks"),
    ("GET", "/"),
    ("GET", "/dashboard/app.js"),
    ("GET", "/dashboard/style.css"),
];

/// Build the application router.
pub fn router(state: AppState) -> Router {
    let protected = Router::new()
        .route("/v1/studies", post(studies::create).get(studies::list))
        .route(
            "/v1/studies/{id}",
            get(studies::get_one)
                .delete(studies::delete)
                .patch(studies::patch),
        )
        .route("/v1/events", get(events::all_events))
        .route("/v1/studies/{id}/report", get(report::study_report))
        .route("/v1/compare", get(compare::compare))
        .route("/v1/compare/plots/{file}", get(compare::compare_plot))
        .route("/v1/compare/report", get(report::compare_report))
        .route("/v1/studies/{id}/result", get(results::result))
        .route("/v1/studies/{id}/events", get(events::events))
        .route("/v1/studies/{id}/cancel", post(studies::cancel))
        .route("/v1/studies/{id}/chunks", get(nodes::chunks))
        .route("/v1/nodes", get(nodes::nodes))
        .route("/v1/studies/{id}/plots/{file}", get(plots::plot))
        .route_layer(middleware::from_fn_with_state(
            state.clone(),
            auth::require_token,
        ));
    let public = Router::new()
        .route("/v1/vehicles/default", get(catalog::default_vehicle))
        .route("/v1/vehicles/{preset}", get(catalog::vehicle_preset))
        .route("/v1/examples", get(catalog::examples))
        .route("/healthz", get(health::healthz))
        .route("/readyz", get(health::readyz))
        .route("/metrics", get(health::metrics))
        .route("/openapi.json", get(health::openapi))
        .route("/", get(dashboard::index))
        .route("/dashboard/app.js", get(dashboard::app_js))
        .route("/dashboard/style.css", get(dashboard::style_css));
    let cors = cors(&state.settings.cors_origins);
    let app = public
        .merge(protected)
        .fallback(not_found)
        .method_not_allowed_fallback(method_not_allowed);
    let app = match cors {
        Some(c) => app.layer(c),
        None => app,
    };
    app.layer(telemetry::trace_layer()).with_state(state)
}

/// CORS for the configured browser origins (none: no CORS headers at all).
fn cors(origins: &[HeaderValue]) -> Option<CorsLayer> {
    if origins.is_empty() {
        return None;
    }
    Some(
        CorsLayer::new()
            .allow_origin(AllowOrigin::list(origins.iter().cloned()))
            .allow_methods([Method::GET, Method::POST, Method::PATCH, Method::DELETE])
            .allow_headers([
                header::CONTENT_TYPE,
                header::AUTHORIZATION,
                header::ACCEPT,
                HeaderName::from_static("idempotency-key"),
            ])
            .expose_headers([
                header::LOCATION,
                header::RETRY_AFTER,
                HeaderName::from_static("idempotent-replayed"),
            ])
            .max_age(std::time::Duration::from_secs(600)),
    )
}

async fn not_found(method: Method, uri: Uri) -> ApiError {
    ApiError::RouteNotFound {
        method: method.to_string(),
        path: uri.path().to_string(),
    }
}

async fn method_not_allowed(method: Method) -> ApiError {
    ApiError::MethodNotAllowed(method.to_string())
}
