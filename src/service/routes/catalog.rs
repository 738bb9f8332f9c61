//! Read-only reference data: the vehicle presets and the example specs.

use axum::extract::Path;
use axum::http::{header, HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::Json;
use serde_json::{json, Value};

use crate::error::FieldError;
use crate::params::{VehicleParams, VehiclePreset};
use crate::service::problem::{ApiError, PROBLEM_JSON};

/// GET /v1/vehicles/default
pub async fn default_vehicle() -> Json<VehicleParams> {
    Json(VehicleParams::default())
}

/// GET /v1/vehicles/{preset}: a preset's parameters (`appendix_iv`, `appendix_viii`;
/// `default` is the Table IV.1 car). An unknown name is a 404 problem naming the presets.
pub async fn vehicle_preset(Path(name): Path<String>) -> Response {
    if let Some(p) = VehiclePreset::from_name(&name) {
        return Json(p.params()).into_response();
    }
    // The problem document of a missing route, retitled for a missing preset.
    let mut p = ApiError::RouteNotFound {
        method: "GET".into(),
        path: format!("/v1/vehicles/{name}"),
    }
    .problem();
    p.type_uri = p
        .type_uri
        .replace("route-not-found", "vehicle-preset-not-found");
    p.title = "No such vehicle preset".into();
    p.detail = format!(
        "no vehicle preset `{name}`; one of default, {}",
        VehiclePreset::NAMES.join(", ")
    );
    p.errors = vec![FieldError::new("preset", p.detail.clone())];
    (
        StatusCode::NOT_FOUND,
        [(header::CONTENT_TYPE, HeaderValue::from_static(PROBLEM_JSON))],
        serde_json::to_vec(&p).unwrap_or_default(),
    )
        .into_response()
}

/// GET /v1/examples
pub async fn examples() -> Json<Value> {
    let items: Vec<Value> = crate::study::examples()
        .into_iter()
        .map(|(name, spec)| json!({ "name": name, "spec": spec }))
        .collect();
    Json(json!({ "items": items }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn a_preset_is_served_and_an_unknown_one_is_a_404_problem_naming_the_presets() {
        let r = vehicle_preset(Path("appendix_viii".into())).await;
        assert_eq!(r.status(), StatusCode::OK);
        let body = axum::body::to_bytes(r.into_body(), 1 << 20).await.unwrap();
        let v: VehicleParams = serde_json::from_slice(&body).unwrap();
        assert_eq!(v, VehicleParams::appendix_viii());
        let r = vehicle_preset(Path("appendix_ix".into())).await;
        assert_eq!(r.status(), StatusCode::NOT_FOUND);
        assert_eq!(r.headers()[header::CONTENT_TYPE], PROBLEM_JSON);
        let body = axum::body::to_bytes(r.into_body(), 1 << 20).await.unwrap();
        let p: Value = serde_json::from_slice(&body).unwrap();
        assert!(p["type"]
            .as_str()
            .unwrap()
            .ends_with("vehicle-preset-not-found"));
        assert!(p["detail"].as_str().unwrap().contains("appendix_viii"));
        assert_eq!(p["status"], 404);
    }
}
