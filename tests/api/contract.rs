//! The OpenAPI document (generated from the types, src/service/openapi/) and the served
//! router agree; specs and real responses of every kind validate against the document's
//! schemas with a JSON Schema 2020-12 validator.

use std::collections::BTreeSet;
use std::time::Duration;

use reqwest::Method;
use serde_json::{json, Value};

use crate::helpers::{quick_spec, TestServer};

fn doc() -> Value {
    rockstudy::service::openapi::document()
        .expect("the document")
        .clone()
}

/// A validator of the document's schema `name` (`#/components/schemas/{name}`): the
/// document itself with a root `$ref`, so every reference inside resolves locally.
fn validator(doc: &Value, name: &str) -> jsonschema::Validator {
    let mut root = doc.clone();
    root["$ref"] = Value::String(format!("#/components/schemas/{name}"));
    jsonschema::draft202012::new(&root)
        .unwrap_or_else(|e| panic!("schema {name} does not compile: {e}"))
}

/// Every violation of `v` against `schema`, as `path: message`.
fn violations(schema: &jsonschema::Validator, v: &Value) -> Vec<String> {
    schema
        .iter_errors(v)
        .map(|e| format!("{}: {e}", e.instance_path()))
        .collect()
}

fn validate(doc: &Value, name: &str, v: &Value) -> Vec<String> {
    violations(&validator(doc, name), v)
}

fn tiny_specs() -> Vec<Value> {
    vec![
        quick_spec(),
        json!({"kind":"sweep","model":"scm","mode":"steady_state","speeds_mph":{"from":8,"to":25,"step":0.05},"duration_s":30,"steady":{"block_cycles":4}}),
        json!({"kind":"sensitivity","speeds_mph":{"from":14,"to":16,"step":1},"duration_s":1,"parameters":{"k":[40000,50000]},"morris":{"ranges":{"k":[30000,50000]},"trajectories":2}}),
        json!({"kind":"optimize","preset":"group1","objective":"min_wheel_load","method":"nelder_mead","constraints":[{"quantity":"static_deflection_in","max":2.5}]}),
        json!({"kind":"simulate","speed_mph":15,"vehicle_preset":"appendix_viii","vehicle":{"k":40000}}),
    ]
}

/// A small study of every kind (seconds each), run through the real server.
fn one_of_every_kind() -> Vec<Value> {
    vec![
        json!({"kind":"simulate","model":"mcm","speed_mph":15,"duration_s":2,"initial":"unloaded"}),
        json!({"kind":"sweep","model":"mcm","speeds_mph":{"from":10,"to":20,"step":5},"duration_s":3}),
        json!({"kind":"sweep","model":"scm","mode":"steady_state","speeds_mph":{"from":10,"to":16,"step":3}}),
        json!({"kind":"sensitivity","model":"mcm","speeds_mph":{"from":12,"to":18,"step":3},"duration_s":3,"parameters":{"c_t":[400],"k":[35000]}}),
        json!({"kind":"sensitivity","model":"mcm","speeds_mph":{"from":12,"to":18,"step":3},"duration_s":3,"morris":{"ranges":{"k":[30000,60000],"c_t":[0,600]},"trajectories":2,"levels":4,"seed":1}}),
        json!({"kind":"optimize","model":"mcm","preset":"group1","method":"pattern_search","speeds_mph":{"from":12,"to":18,"step":3},"duration_s":3,"max_evaluations":6}),
        json!({"kind":"stochastic","model":"scm","speed_mph":17,"track_psd":{"h":0.05},"frequency":{"from_rad_s":0.05,"to_rad_s":25,"points":20}}),
        json!({"kind":"stochastic","model":"scm","speeds_mph":{"from":5,"to":20,"step":5},"track_psd":{"h":0.05}}),
        json!({"kind":"stochastic_optimize","model":"scm","speed_mph":17,"method":"rotating_coordinates","design":{"k":[20000,60000],"c_t":[0,800]},"max_evaluations":6}),
        json!({"kind":"monte_carlo","model":"scm","speed_mph":17,"realizations":4,"duration_s":40,"seed":1,"track_psd":{"h":1.0}}),
        json!({"kind":"periodic_response","speeds_mph":{"from":11.5,"to":25},"continuation":{"method":"arclength","max_points":6}}),
        json!({"kind":"fleet","model":"mcm","speeds_mph":{"from":14,"to":18,"step":2},"duration_s":3,
               "uncertain":{"f_t":{"dist":"uniform","low":6000,"high":10000}},"samples":4}),
        json!({"kind":"sobol","model":"mcm","speeds_mph":{"from":16,"to":18,"step":2},"duration_s":3,
               "uncertain":{"f_t":{"dist":"uniform","low":6000,"high":10000},"k":{"dist":"normal","sd":2000}},
               "base_samples":8,"bootstrap":20}),
    ]
}

#[test]
fn the_document_is_valid_openapi_3_1() {
    // The OpenAPI Initiative's schema of 3.1 documents (its `$id` names the version;
    // Apache-2.0, from the OpenAPI-Specification repository), checked in.
    let meta: Value = serde_json::from_str(include_str!("../data/openapi-3.1-schema.json"))
        .expect("the OAS 3.1 schema");
    let oas = jsonschema::draft202012::new(&meta).expect("the OAS 3.1 schema compiles");
    let doc = doc();
    let errs = violations(&oas, &doc);
    assert!(
        errs.is_empty(),
        "not a valid OpenAPI 3.1 document: {errs:#?}"
    );
    // And it does catch a broken one.
    let mut broken = doc.clone();
    broken["info"].as_object_mut().unwrap().remove("title");
    broken["paths"]["/v1/studies"]["post"]["parameters"][0]["in"] = json!("body");
    assert!(violations(&oas, &broken).len() >= 2);
}

#[test]
fn every_example_spec_and_its_effective_inputs_validate_against_the_document() {
    // What a client sends, and what a result echoes as `inputs` (every default filled in).
    let doc = doc();
    let spec = validator(&doc, "StudySpec");
    let examples = rockstudy::study::examples();
    assert!(!examples.is_empty());
    let mut all = Vec::new();
    let named = examples
        .into_iter()
        .map(|(n, s)| (n.to_string(), s))
        .chain(tiny_specs().into_iter().map(|s| (s.to_string(), s)));
    for (name, raw) in named {
        let parsed = rockstudy::StudySpec::from_value(raw.clone())
            .unwrap_or_else(|e| panic!("the library rejects {name}: {e}"));
        let inputs = serde_json::to_value(&*parsed).unwrap();
        for e in violations(&spec, &raw) {
            all.push(format!("{name} (as written): {e}"));
        }
        for e in violations(&spec, &inputs) {
            all.push(format!("{name} (effective inputs): {e}"));
        }
    }
    assert!(all.is_empty(), "{all:#?}");
}

#[test]
fn the_validator_rejects_what_the_library_rejects_structurally() {
    let doc = doc();
    let spec = validator(&doc, "StudySpec");
    for bad in [
        json!({"kind":"teleport"}),
        json!({"speed_mph":15}),
        json!({"kind":"simulate"}),
        json!({"kind":"simulate","speed_mph":"fast"}),
        json!({"kind":"simulate","speed_mph":15,"bogus":1}),
        json!({"kind":"simulate","speed_mph":15,"vehicle":{"mass":1}}),
        json!({"kind":"simulate","speed_mph":15,"vehicle":{"k":"stiff"}}),
        json!({"kind":"simulate","speed_mph":15,"vehicle_preset":"appendix_x"}),
        json!({"kind":"simulate","speed_mph":15,"model":"xyz"}),
        json!({"kind":"simulate","speed_mph":15,"initial":{"x":[0,0,0,0,0,0],"w":[]}}),
        json!({"kind":"sweep","speeds_mph":{"from":1,"to":2}}),
        json!({"kind":"sweep","speeds_mph":[10, 11, 12]}),
        json!({"kind":"sweep","speeds_mph":{"from":"8","to":25,"step":1}}),
        json!({"kind":"fleet","uncertain":{"k":{"dist":"cauchy","scale":1}}}),
        json!({"kind":"sobol","uncertain":{"k":{"dist":"uniform","low":1}}}),
    ] {
        assert!(
            rockstudy::StudySpec::from_value(bad.clone()).is_err(),
            "the library accepts {bad}"
        );
        assert!(!violations(&spec, &bad).is_empty(), "{bad} passed");
    }
    // And what it accepts passes.
    assert!(violations(&spec, &quick_spec()).is_empty());
}

#[test]
fn the_kind_enum_and_discriminators_match_the_library() {
    let doc = doc();
    let schemas = &doc["components"]["schemas"];
    let kinds: Vec<&str> = schemas["Kind"]["enum"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(Value::as_str)
        .collect();
    assert_eq!(kinds, rockstudy::study::KINDS);
    let lib: BTreeSet<&str> = rockstudy::study::KINDS.iter().copied().collect();
    for name in ["StudySpec", "Result"] {
        let mapping = schemas[name]["discriminator"]["mapping"]
            .as_object()
            .unwrap_or_else(|| panic!("{name} has no discriminator mapping"));
        let mapped: BTreeSet<&str> = mapping.keys().map(String::as_str).collect();
        assert_eq!(mapped, lib, "{name}");
        assert_eq!(
            schemas[name]["oneOf"].as_array().map(Vec::len),
            Some(lib.len()),
            "{name}"
        );
        // Each mapped schema requires its own tag.
        for (kind, r) in mapping {
            let target = doc
                .pointer(r.as_str().unwrap().trim_start_matches('#'))
                .unwrap();
            assert_eq!(
                target["properties"]["kind"]["const"], *kind,
                "{name} {kind}"
            );
        }
    }
    let vehicle = serde_json::to_value(rockstudy::params::VehicleParams::default()).unwrap();
    assert!(validate(&doc, "VehicleParams", &vehicle).is_empty());
    let props = schemas["VehicleParams"]["properties"].as_object().unwrap();
    for k in props.keys() {
        assert!(
            vehicle.get(k).is_some(),
            "documented vehicle field {k} does not exist"
        );
    }
    assert_eq!(props.len(), vehicle.as_object().unwrap().len());
}

#[tokio::test]
async fn real_responses_of_every_kind_validate_against_the_document() {
    let doc = doc();
    let result = validator(&doc, "Result");
    let study = validator(&doc, "Study");
    let specs = one_of_every_kind();
    let covered: BTreeSet<&str> = specs.iter().filter_map(|s| s["kind"].as_str()).collect();
    let lib: BTreeSet<&str> = rockstudy::study::KINDS.iter().copied().collect();
    assert_eq!(covered, lib, "a kind has no case here");

    let s = TestServer::spawn().await;
    let mut all = Vec::new();
    let mut ids = Vec::new();
    for spec in &specs {
        let r = s.submit(spec).await;
        let status = r.status().as_u16();
        let accepted: Value = r.json().await.unwrap();
        assert_eq!(status, 202, "{spec}: {accepted}");
        for e in validate(&doc, "Accepted", &accepted) {
            all.push(format!("Accepted: {e}"));
        }
        ids.push(accepted["id"].as_str().unwrap().to_string());
    }
    for (id, spec) in ids.iter().zip(&specs) {
        let kind = spec["kind"].as_str().unwrap();
        let st = s.wait_terminal(id, Duration::from_secs(300)).await;
        assert_eq!(st["status"], "succeeded", "{spec}: {st}");
        for e in violations(&study, &s.study(id).await) {
            all.push(format!("{kind} Study: {e}"));
        }
        let body = s.get_json(&format!("/v1/studies/{id}/result")).await;
        assert_eq!(body["kind"], kind);
        for e in violations(&result, &body) {
            all.push(format!("{kind} Result: {e}"));
        }
        // The kind's own result schema, directly (the oneOf above would also pass a
        // result that matched another kind's).
        let own = doc["components"]["schemas"]["Result"]["discriminator"]["mapping"][kind]
            .as_str()
            .unwrap()
            .rsplit('/')
            .next()
            .unwrap()
            .to_string();
        for e in validate(&doc, &own, &body) {
            all.push(format!("{kind} {own}: {e}"));
        }
        // The output is typed: it has required members, and a result without one fails.
        let output = doc["components"]["schemas"][&own]["allOf"][0]["$ref"]
            .as_str()
            .and_then(|r| doc.pointer(r.trim_start_matches('#')))
            .unwrap_or_else(|| panic!("{own} has no output schema"));
        let required: Vec<&str> = output["required"]
            .as_array()
            .map(|a| a.iter().filter_map(Value::as_str).collect())
            .unwrap_or_default();
        assert!(!required.is_empty(), "{kind}: the output requires nothing");
        for member in required {
            let mut broken = body.clone();
            broken.as_object_mut().unwrap().remove(member);
            assert!(
                !violations(&result, &broken).is_empty(),
                "{kind}: a result without `{member}` passed"
            );
        }
        let chunks = s.get_json(&format!("/v1/studies/{id}/chunks")).await;
        for e in validate(&doc, "ChunkList", &chunks) {
            all.push(format!("{kind} ChunkList: {e}"));
        }
    }
    for e in validate(
        &doc,
        "StudyPage",
        &s.get_json("/v1/studies?limit=500").await,
    ) {
        all.push(format!("StudyPage: {e}"));
    }
    for e in validate(&doc, "NodeList", &s.get_json("/v1/nodes").await) {
        all.push(format!("NodeList: {e}"));
    }
    // Studies of different kinds side by side.
    let compare = format!("/v1/compare?ids={},{}", ids[0], ids[1]);
    for e in validate(&doc, "Comparison", &s.get_json(&compare).await) {
        all.push(format!("Comparison: {e}"));
    }
    let r = s.submit(&json!({"kind":"simulate","speed_mph":-1})).await;
    assert_eq!(r.status().as_u16(), 422);
    for e in validate(&doc, "Problem", &r.json::<Value>().await.unwrap()) {
        all.push(format!("Problem: {e}"));
    }
    // A result that lost a required member, or carries a wrong type, is refused.
    let body = s.get_json(&format!("/v1/studies/{}/result", ids[0])).await;
    let mut broken = body.clone();
    broken.as_object_mut().unwrap().remove("inputs");
    assert!(
        !violations(&result, &broken).is_empty(),
        "missing inputs passed"
    );
    let mut broken = body;
    broken["kind"] = json!("sweep");
    assert!(
        !violations(&result, &broken).is_empty(),
        "a simulate result passed as a sweep"
    );
    assert!(all.is_empty(), "{all:#?}");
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
    let checked_in: Value = serde_json::from_str(include_str!("../../openapi/openapi.json"))
        .expect("openapi/openapi.json");
    assert_eq!(served, checked_in, "openapi/openapi.json is stale");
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

/// The schema of the spec member at dotted `path` (`solver.step_s`, `uncertain.f_t.mean`,
/// `design[0]`) under `schema`, following `$ref`, `allOf` / `anyOf` / `oneOf` branches,
/// properties, map values and array items.
fn schema_at<'a>(doc: &'a Value, schema: &'a Value, path: &[&str]) -> Option<&'a Value> {
    if let Some(r) = schema.get("$ref").and_then(Value::as_str) {
        return schema_at(doc, doc.pointer(r.trim_start_matches('#'))?, path);
    }
    let Some((first, rest)) = path.split_first() else {
        return Some(schema);
    };
    for key in ["allOf", "anyOf", "oneOf"] {
        for branch in schema
            .get(key)
            .and_then(Value::as_array)
            .into_iter()
            .flatten()
        {
            if let Some(s) = schema_at(doc, branch, path) {
                return Some(s);
            }
        }
    }
    let (name, index) = match first.split_once('[') {
        Some((n, i)) => (n, Some(i.trim_end_matches(']'))),
        None => (*first, None),
    };
    let member = schema
        .pointer(&format!("/properties/{name}"))
        .or_else(|| schema.get("additionalProperties").filter(|s| s.is_object()))?;
    match index {
        Some(_) => schema_at(doc, member.get("items")?, rest),
        None => schema_at(doc, member, rest),
    }
}

/// Every number (and null) leaf of a spec document, with its dotted path.
fn leaves(v: &Value, path: String, out: &mut Vec<String>) {
    match v {
        Value::Object(m) => {
            for (k, x) in m {
                let p = if path.is_empty() {
                    k.clone()
                } else {
                    format!("{path}.{k}")
                };
                leaves(x, p, out);
            }
        }
        Value::Array(a) => {
            for (i, x) in a.iter().enumerate() {
                leaves(x, format!("{path}[{i}]"), out);
            }
        }
        Value::Number(_) | Value::Null => out.push(path),
        _ => {}
    }
}

/// Set the leaf at dotted `path`.
fn set_at(v: &mut Value, path: &str, x: Value) {
    let mut cur = v;
    for part in path.split('.') {
        cur = match part.split_once('[') {
            Some((n, i)) => &mut cur[n][i.trim_end_matches(']').parse::<usize>().unwrap()],
            None => &mut cur[part],
        };
    }
    *cur = x;
}

/// The errors of parsing and validating `spec` at exactly `field`.
fn errors_at(spec: &Value, field: &str) -> Vec<String> {
    match rockstudy::StudySpec::from_value(spec.clone()) {
        Ok(_) => Vec::new(),
        Err(e) => e
            .fields()
            .iter()
            .filter(|f| f.field == field)
            .map(|f| f.message.clone())
            .collect(),
    }
}

/// Every range the document declares on a spec field is the one the validator enforces:
/// at an inclusive bound the field has no range error, just past any bound it has an error
/// — so a schema narrower or wider than the `Validator` fails here. Checked on every
/// member of the examples' effective specs (every default spelled out).
#[test]
fn the_documented_ranges_are_the_validators() {
    let doc = doc();
    let range_error =
        |m: &String| m.starts_with("must be between") || m.starts_with("must be a finite");
    let mut checked = BTreeSet::new();
    let mut wrong = Vec::new();
    for (name, example) in rockstudy::study::examples() {
        let kind = example["kind"].as_str().unwrap().to_string();
        let effective =
            serde_json::to_value(&*rockstudy::StudySpec::from_value(example).unwrap()).unwrap();
        let own = doc["components"]["schemas"]["StudySpec"]["discriminator"]["mapping"][&kind]
            .as_str()
            .and_then(|r| doc.pointer(r.trim_start_matches('#')))
            .unwrap_or_else(|| panic!("no spec schema of {kind}"));
        let mut paths = Vec::new();
        leaves(&effective, String::new(), &mut paths);
        for path in paths {
            let parts: Vec<&str> = path.split('.').collect();
            let Some(s) = schema_at(&doc, own, &parts) else {
                continue;
            };
            let integer = s["type"] == "integer"
                || s["type"]
                    .as_array()
                    .is_some_and(|t| t.contains(&json!("integer")));
            for (key, lower, inclusive) in [
                ("minimum", true, true),
                ("maximum", false, true),
                ("exclusiveMinimum", true, false),
            ] {
                let Some(b) = s.get(key).and_then(Value::as_f64) else {
                    continue;
                };
                // usize's own `minimum: 0` is the type's, not a validator's.
                if integer && key == "minimum" && b == 0.0 {
                    continue;
                }
                if !checked.insert((kind.clone(), path.clone(), key)) {
                    continue;
                }
                let past = if integer {
                    if lower {
                        b - 1.0
                    } else {
                        b + 1.0
                    }
                } else {
                    let d = (b.abs() * 1e-6).max(1e-300);
                    if lower {
                        b - d
                    } else {
                        b + d
                    }
                };
                let num = |x: f64| if integer { json!(x as i64) } else { json!(x) };
                let mut at = effective.clone();
                set_at(&mut at, &path, num(b));
                let at_errors: Vec<String> = errors_at(&at, &path)
                    .into_iter()
                    .filter(range_error)
                    .collect();
                if inclusive && !at_errors.is_empty() {
                    wrong.push(format!(
                        "{name}: {path} = {b} (its {key}) is refused: {at_errors:?}"
                    ));
                }
                let mut out = effective.clone();
                set_at(&mut out, &path, num(if inclusive { past } else { b }));
                if errors_at(&out, &path).is_empty() {
                    wrong.push(format!("{name}: {path} past its {key} {b} is accepted"));
                }
            }
        }
    }
    assert!(wrong.is_empty(), "{wrong:#?}");
    // Not vacuous: the documented bounds reach the solver, track, criteria, vehicle,
    // sweep, stochastic and optimization fields.
    let fields: BTreeSet<&str> = checked.iter().map(|(_, p, _)| p.as_str()).collect();
    for f in [
        "solver.rtol",
        "track.cross_level_in",
        "criteria.settle_s",
        "vehicle.m_c",
        "vehicle.f_t",
        "speeds_mph.from",
        "starts",
    ] {
        assert!(fields.contains(f), "{f} was not checked: {fields:?}");
    }
    assert!(checked.len() >= 60, "only {} bounds checked", checked.len());
}
