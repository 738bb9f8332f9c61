//! The OpenAPI document and the served router agree; example specs validate against the
//! document's schemas.

use reqwest::Method;
use serde_json::{json, Value};

use crate::helpers::{quick_spec, TestServer};

fn doc() -> Value {
    serde_yaml::from_str(include_str!("../../openapi/openapi.yaml")).expect("openapi.yaml")
}

fn resolve<'a>(doc: &'a Value, r: &str) -> &'a Value {
    let mut cur = doc;
    for part in r.trim_start_matches("#/").split('/') {
        cur = &cur[part];
    }
    assert!(!cur.is_null(), "dangling $ref {r}");
    cur
}

fn type_ok(t: &str, v: &Value) -> bool {
    match t {
        "object" => v.is_object(),
        "array" => v.is_array(),
        "string" => v.is_string(),
        "boolean" => v.is_boolean(),
        "null" => v.is_null(),
        "integer" => v.is_i64() || v.is_u64(),
        "number" => v.is_number(),
        _ => false,
    }
}

/// A structural JSON Schema check (the subset the document uses).
fn check(doc: &Value, schema: &Value, v: &Value, path: &str, errs: &mut Vec<String>) {
    if let Some(r) = schema["$ref"].as_str() {
        return check(doc, resolve(doc, r), v, path, errs);
    }
    if let Some(one) = schema["oneOf"].as_array() {
        if let Some(prop) = schema["discriminator"]["propertyName"].as_str() {
            let tag = v[prop].as_str().unwrap_or("");
            match schema["discriminator"]["mapping"][tag].as_str() {
                Some(r) => check(doc, resolve(doc, r), v, path, errs),
                None => errs.push(format!(
                    "{path}.{prop}: `{tag}` not in the discriminator mapping"
                )),
            }
        } else {
            let n = one
                .iter()
                .filter(|s| {
                    let mut e = Vec::new();
                    check(doc, s, v, path, &mut e);
                    e.is_empty()
                })
                .count();
            if n != 1 {
                errs.push(format!("{path}: matches {n} of oneOf"));
            }
        }
        return;
    }
    let types: Vec<&str> = match &schema["type"] {
        Value::String(t) => vec![t.as_str()],
        Value::Array(a) => a.iter().filter_map(Value::as_str).collect(),
        _ => vec![],
    };
    if !types.is_empty() && !types.iter().any(|t| type_ok(t, v)) {
        errs.push(format!("{path}: {v} is not of type {types:?}"));
        return;
    }
    if let Some(c) = schema.get("const") {
        if c != v {
            errs.push(format!("{path}: {v} != const {c}"));
        }
    }
    if let Some(e) = schema["enum"].as_array() {
        if !e.contains(v) {
            errs.push(format!("{path}: {v} not in enum {e:?}"));
        }
    }
    if let (Some(x), Some(min)) = (v.as_f64(), schema["minimum"].as_f64()) {
        if x < min {
            errs.push(format!("{path}: {x} < minimum {min}"));
        }
    }
    if let (Some(x), Some(max)) = (v.as_f64(), schema["maximum"].as_f64()) {
        if x > max {
            errs.push(format!("{path}: {x} > maximum {max}"));
        }
    }
    if let Some(obj) = v.as_object() {
        for r in schema["required"].as_array().into_iter().flatten() {
            let r = r.as_str().unwrap_or("");
            if !obj.contains_key(r) {
                errs.push(format!("{path}: missing required `{r}`"));
            }
        }
        let props = schema["properties"].as_object();
        for (k, val) in obj {
            let sub = format!("{path}.{k}");
            match props.and_then(|p| p.get(k)) {
                Some(s) => check(doc, s, val, &sub, errs),
                None => match &schema["additionalProperties"] {
                    Value::Bool(false) => errs.push(format!("{sub}: not allowed by the schema")),
                    s @ Value::Object(_) => check(doc, s, val, &sub, errs),
                    _ => {}
                },
            }
        }
    }
    if let Some(arr) = v.as_array() {
        if let Some(n) = schema["minItems"].as_u64() {
            if (arr.len() as u64) < n {
                errs.push(format!("{path}: fewer than {n} items"));
            }
        }
        if let Some(n) = schema["maxItems"].as_u64() {
            if (arr.len() as u64) > n {
                errs.push(format!("{path}: more than {n} items"));
            }
        }
        if schema["items"].is_object() {
            for (i, x) in arr.iter().enumerate() {
                check(doc, &schema["items"], x, &format!("{path}[{i}]"), errs);
            }
        }
    }
}

fn validate_spec(doc: &Value, v: &Value) -> Vec<String> {
    let mut errs = Vec::new();
    check(
        doc,
        &json!({"$ref": "#/components/schemas/StudySpec"}),
        v,
        "$",
        &mut errs,
    );
    errs
}

fn tiny_specs() -> Vec<Value> {
    vec![
        quick_spec(),
        json!({"kind":"sweep","model":"scm","mode":"steady_state","speeds_mph":{"from":8,"to":25,"step":0.05},"duration_s":30,"steady":{"block_cycles":4}}),
        json!({"kind":"sensitivity","speeds_mph":{"from":14,"to":16,"step":1},"duration_s":1,"parameters":{"k":[40000,50000]},"morris":{"ranges":{"k":[30000,50000]},"trajectories":2}}),
        json!({"kind":"optimize","preset":"group1","objective":"min_wheel_load","method":"nelder_mead","constraints":[{"quantity":"static_deflection_in","max":2.5}]}),
    ]
}

#[test]
fn every_example_spec_validates_against_the_document() {
    let doc = doc();
    let examples = rockstudy::study::examples();
    assert!(!examples.is_empty());
    for (name, spec) in examples {
        rockstudy::StudySpec::from_value(spec.clone()).expect("library accepts the example");
        let errs = validate_spec(&doc, &spec);
        assert!(errs.is_empty(), "example {name}: {errs:?}");
    }
    for spec in tiny_specs() {
        rockstudy::StudySpec::from_value(spec.clone()).expect("library accepts");
        let errs = validate_spec(&doc, &spec);
        assert!(errs.is_empty(), "{spec}: {errs:?}");
    }
}

#[test]
fn every_examples_effective_inputs_validate_against_the_document() {
    // What a result echoes as `inputs` (Result.inputs: StudySpec) is a spec the
    // document accepts, every default filled in.
    let doc = doc();
    let mut all = Vec::new();
    for (name, spec) in rockstudy::study::examples() {
        let parsed = rockstudy::StudySpec::from_value(spec).expect("valid example");
        let inputs = serde_json::to_value(&*parsed).unwrap();
        for e in validate_spec(&doc, &inputs) {
            all.push(format!("{name}: {e}"));
        }
    }
    assert!(all.is_empty(), "{all:#?}");
}

#[test]
fn the_schema_checker_rejects_what_the_library_rejects_structurally() {
    let doc = doc();
    for bad in [
        json!({"kind":"teleport"}),
        json!({"kind":"simulate"}),
        json!({"kind":"simulate","speed_mph":"fast"}),
        json!({"kind":"simulate","speed_mph":15,"vehicle":{"mass":1}}),
        json!({"kind":"sweep","speeds_mph":{"from":1,"to":2}}),
        json!({"kind":"sweep","speeds_mph":[10, 11, 12]}),
        json!({"kind":"simulate","speed_mph":15,"model":"xyz"}),
    ] {
        assert!(!validate_spec(&doc, &bad).is_empty(), "{bad} passed");
        assert!(rockstudy::StudySpec::from_value(bad.clone()).is_err());
    }
}

#[test]
fn the_kind_enum_and_vehicle_schema_match_the_library() {
    let doc = doc();
    let kinds: Vec<&str> = doc["components"]["schemas"]["Kind"]["enum"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(Value::as_str)
        .collect();
    assert_eq!(kinds, rockstudy::study::KINDS);
    let mapping = doc["components"]["schemas"]["StudySpec"]["discriminator"]["mapping"]
        .as_object()
        .unwrap();
    let mut mapped: Vec<&str> = mapping.keys().map(String::as_str).collect();
    let mut lib = rockstudy::study::KINDS.to_vec();
    mapped.sort();
    lib.sort();
    assert_eq!(mapped, lib);
    let vehicle = serde_json::to_value(rockstudy::params::VehicleParams::default()).unwrap();
    let mut errs = Vec::new();
    check(
        &doc,
        &json!({"$ref":"#/components/schemas/VehicleParams"}),
        &vehicle,
        "$",
        &mut errs,
    );
    assert!(errs.is_empty(), "{errs:?}");
    let props = doc["components"]["schemas"]["VehicleParams"]["properties"]
        .as_object()
        .unwrap();
    for k in props.keys() {
        assert!(
            vehicle.get(k).is_some(),
            "documented vehicle field {k} does not exist"
        );
    }
}

#[test]
fn every_route_the_router_serves_is_documented_and_vice_versa() {
    let doc = doc();
    let paths = doc["paths"].as_object().unwrap();
    for (m, p) in rockstudy::service::routes::ROUTES {
        assert!(
            paths
                .get(*p)
                .is_some_and(|item| item[m.to_lowercase()].is_object()),
            "{m} {p} is served but not documented"
        );
    }
    for (p, item) in paths {
        for m in item.as_object().unwrap().keys() {
            if ["get", "post", "put", "patch", "delete"].contains(&m.as_str()) {
                assert!(
                    rockstudy::service::routes::ROUTES
                        .iter()
                        .any(|(rm, rp)| rm.eq_ignore_ascii_case(m) && rp == p),
                    "{m} {p} is documented but not in ROUTES"
                );
            }
        }
    }
}

#[tokio::test]
async fn every_documented_operation_is_served_by_the_real_server() {
    let s = TestServer::spawn().await;
    let doc = doc();
    let id = s.submit_ok(&quick_spec()).await;
    s.wait_terminal(&id, std::time::Duration::from_secs(30))
        .await;
    // Order: DELETE last.
    let mut ops = Vec::new();
    for (p, item) in doc["paths"].as_object().unwrap() {
        for m in item.as_object().unwrap().keys() {
            if let Ok(method) = m.to_uppercase().parse::<Method>() {
                if ["GET", "POST", "DELETE"].contains(&method.as_str()) {
                    ops.push((method, p.replace("{id}", &id)));
                }
            }
        }
    }
    ops.sort_by_key(|(m, _)| *m == Method::DELETE);
    for (m, p) in ops {
        let r = s
            .req(m.clone(), &p)
            .header("content-type", "application/json")
            .body(quick_spec().to_string())
            .send()
            .await
            .unwrap();
        let status = r.status().as_u16();
        let body = r.text().await.unwrap_or_default();
        assert!(
            status != 405 && !body.contains("route-not-found"),
            "{m} {p}: {status} {body}"
        );
        assert!(status < 500, "{m} {p}: {status} {body}");
    }
}

#[tokio::test]
async fn reference_routes_health_metrics_and_openapi() {
    let s = TestServer::spawn().await;
    let v = s.get_json("/v1/vehicles/default").await;
    assert_eq!(
        v,
        serde_json::to_value(rockstudy::params::VehicleParams::default()).unwrap()
    );
    let ex = s.get_json("/v1/examples").await;
    let items = ex["items"].as_array().unwrap();
    assert_eq!(items.len(), rockstudy::study::examples().len());
    for item in items {
        let id = s.submit_ok(&item["spec"]).await;
        assert!(!id.is_empty());
    }
    assert_eq!(s.get_json("/healthz").await["status"], "ok");
    assert_eq!(s.get_json("/readyz").await["status"], "ready");
    let served = s.get_json("/openapi.json").await;
    assert_eq!(served, doc());
    let r = s.get("/metrics").await;
    assert!(r.headers()["content-type"]
        .to_str()
        .unwrap()
        .starts_with("text/plain"));
    let text = r.text().await.unwrap();
    for name in [
        "rockstudy_queue_depth",
        "rockstudy_running",
        "rockstudy_studies_succeeded_total",
        "rockstudy_studies_failed_total",
        "rockstudy_studies_cancelled_total",
        "rockstudy_study_duration_seconds_bucket",
        "rockstudy_study_duration_seconds_count",
    ] {
        assert!(text.contains(name), "{name} missing:\n{text}");
    }
}

#[tokio::test]
async fn the_healthcheck_subcommand_probes_healthz() {
    let s = TestServer::spawn().await;
    let addr = s.base.trim_start_matches("http://").to_string();
    let ok = tokio::task::spawn_blocking(move || {
        std::process::Command::new(env!("CARGO_BIN_EXE_rockstudy"))
            .args(["healthcheck", "--addr", &addr])
            .status()
            .unwrap()
    })
    .await
    .unwrap();
    assert!(ok.success());
    // A port that was free a moment ago (nothing listens on it now).
    let closed = {
        let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        l.local_addr().unwrap().to_string()
    };
    let bad = tokio::task::spawn_blocking(move || {
        std::process::Command::new(env!("CARGO_BIN_EXE_rockstudy"))
            .args(["healthcheck", "--addr", &closed])
            .stderr(std::process::Stdio::null())
            .status()
            .unwrap()
    })
    .await
    .unwrap();
    assert!(!bad.success());
}
