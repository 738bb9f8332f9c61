//! The operations of the API: paths, parameters and responses.

use serde_json::{Map, Value};

mod compare;
mod service;
mod studies;

use compare::*;
use service::*;
use studies::*;

/// Every path item, in the order the document lists them.
pub(super) fn paths() -> Map<String, Value> {
    let mut m = Map::new();
    m.insert("/v1/studies".into(), v1_studies());
    m.insert("/v1/studies/{id}".into(), v1_studies_id());
    m.insert("/v1/studies/{id}/result".into(), v1_studies_id_result());
    m.insert("/v1/studies/{id}/events".into(), v1_studies_id_events());
    m.insert("/v1/events".into(), v1_events());
    m.insert("/v1/studies/{id}/report".into(), v1_studies_id_report());
    m.insert("/v1/compare".into(), v1_compare());
    m.insert(
        "/v1/compare/plots/{name}.svg".into(),
        v1_compare_plots_name_svg(),
    );
    m.insert("/v1/compare/report".into(), v1_compare_report());
    m.insert("/v1/studies/{id}/cancel".into(), v1_studies_id_cancel());
    m.insert("/v1/studies/{id}/chunks".into(), v1_studies_id_chunks());
    m.insert("/v1/nodes".into(), v1_nodes());
    m.insert(
        "/v1/studies/{id}/plots/{name}.svg".into(),
        v1_studies_id_plots_name_svg(),
    );
    m.insert("/v1/vehicles/default".into(), v1_vehicles_default());
    m.insert("/v1/vehicles/{preset}".into(), v1_vehicles_preset());
    m.insert("/v1/examples".into(), v1_examples());
    m.insert("/".into(), root());
    m.insert("/dashboard/app.js".into(), dashboard_app_js());
    m.insert("/dashboard/style.css".into(), dashboard_style_css());
    m.insert("/healthz".into(), healthz());
    m.insert("/readyz".into(), readyz());
    m.insert("/metrics".into(), metrics());
    m.insert("/openapi.json".into(), openapi_json());
    m
}
