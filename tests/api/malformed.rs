//! A corpus of bad requests: each gets the right 4xx and a problem document naming the
//! field; the server is healthy afterwards and no study was created.

use reqwest::Method;
use serde_json::{json, Value};

use crate::helpers::{quick_spec, TestServer};

struct Case {
    name: &'static str,
    method: Method,
    path: String,
    content_type: Option<&'static str>,
    body: Option<String>,
    headers: Vec<(&'static str, String)>,
    status: u16,
    field: &'static str,
    /// Text the named field's message must contain (such as its allowed range); "" for
    /// none.
    message: &'static str,
}

fn post(name: &'static str, body: &str, status: u16, field: &'static str) -> Case {
    Case {
        name,
        method: Method::POST,
        path: "/v1/studies".into(),
        content_type: Some("application/json"),
        body: Some(body.to_string()),
        headers: vec![],
        status,
        field,
        message: "",
    }
}

/// 422 for a spec value.
fn spec(name: &'static str, v: Value, field: &'static str) -> Case {
    post(name, &v.to_string(), 422, field)
}

fn sim(patch: Value) -> Value {
    let mut v = json!({"kind":"simulate","speed_mph":15,"duration_s":1});
    merge(&mut v, patch);
    v
}

fn sweep(patch: Value) -> Value {
    let mut v = json!({"kind":"sweep","speeds_mph":{"from":10,"to":12,"step":1},"duration_s":1});
    merge(&mut v, patch);
    v
}

fn sens(patch: Value) -> Value {
    let mut v = json!({"kind":"sensitivity","speeds_mph":{"from":10,"to":12,"step":1},"duration_s":1,"parameters":{"k":[40000]}});
    merge(&mut v, patch);
    v
}

fn opt(patch: Value) -> Value {
    let mut v = json!({"kind":"optimize","speeds_mph":{"from":10,"to":12,"step":1},"duration_s":1,"design":{"k":[30000,50000]}});
    merge(&mut v, patch);
    v
}

/// Shallow-recursive merge; `null` removes a key.
fn merge(base: &mut Value, patch: Value) {
    if let (Some(b), Value::Object(p)) = (base.as_object_mut(), patch) {
        for (k, v) in p {
            if v.is_null() {
                b.remove(&k);
            } else if v.is_object() && b.get(&k).is_some_and(Value::is_object) {
                merge(b.get_mut(&k).unwrap(), v);
            } else {
                b.insert(k, v);
            }
        }
    }
}

fn get(name: &'static str, path: &str, field: &'static str) -> Case {
    Case {
        name,
        method: Method::GET,
        path: path.into(),
        content_type: None,
        body: None,
        headers: vec![],
        status: 400,
        field,
        message: "",
    }
}

fn corpus() -> Vec<Case> {
    let nested = format!("{}{}", "[".repeat(300), "]".repeat(300));
    let mut cases = vec![
        // Not JSON at all: 400.
        post("truncated object", "{", 400, ""),
        post("trailing comma", r#"{"kind":"simulate",}"#, 400, ""),
        post("plain text", "not json", 400, ""),
        post("empty body", "", 400, ""),
        post(
            "trailing garbage",
            r#"{"kind":"simulate","speed_mph":15} x"#,
            400,
            "",
        ),
        post("unclosed array", "[1,2", 400, ""),
        post("single quotes", "{'kind': 'simulate'}", 400, ""),
        post(
            "NaN literal",
            r#"{"kind":"simulate","speed_mph":NaN}"#,
            400,
            "",
        ),
        post(
            "number out of range",
            r#"{"kind":"simulate","speed_mph":1e999}"#,
            400,
            "",
        ),
        post("nesting too deep", &nested, 400, ""),
        post(
            "invalid utf-8 escape",
            r#"{"kind":"simulate\ud800"}"#,
            400,
            "",
        ),
        // JSON but not a spec: 422.
        post("array", "[]", 422, "kind"),
        post("string", r#""simulate""#, 422, "kind"),
        post("number", "42", 422, "kind"),
        post("null", "null", 422, "kind"),
        post("empty object", "{}", 422, "kind"),
        spec("unknown kind", json!({"kind":"teleport"}), "kind"),
        spec("kind not a string", json!({"kind":5}), "kind"),
        spec("missing speed", json!({"kind":"simulate"}), "speed_mph"),
        spec(
            "speed is a string",
            sim(json!({"speed_mph":"fast"})),
            "speed_mph",
        ),
        spec(
            "speed is a bool",
            sim(json!({"speed_mph":true})),
            "speed_mph",
        ),
        spec(
            "speed is an array",
            sim(json!({"speed_mph":[15]})),
            "speed_mph",
        ),
        spec("unknown top-level field", sim(json!({"speed":15})), "speed"),
        spec(
            "unknown vehicle field",
            sim(json!({"vehicle":{"mass":5}})),
            "vehicle.mass",
        ),
        spec(
            "vehicle not an object",
            sim(json!({"vehicle":5})),
            "vehicle",
        ),
        spec(
            "negative car mass",
            sim(json!({"vehicle":{"m_c":-5}})),
            "vehicle.m_c",
        ),
        spec(
            "zero car mass",
            sim(json!({"vehicle":{"m_c":0}})),
            "vehicle.m_c",
        ),
        spec(
            "negative bolster mass",
            sim(json!({"vehicle":{"m_t":-1}})),
            "vehicle.m_t",
        ),
        spec(
            "negative stiffness",
            sim(json!({"vehicle":{"k":-1}})),
            "vehicle.k",
        ),
        spec(
            "inertia is a string",
            sim(json!({"vehicle":{"i_c":"x"}})),
            "vehicle.i_c",
        ),
        spec("negative speed", sim(json!({"speed_mph":-15})), "speed_mph"),
        spec("zero speed", sim(json!({"speed_mph":0})), "speed_mph"),
        spec("absurd speed", sim(json!({"speed_mph":1e6})), "speed_mph"),
        spec(
            "negative duration",
            sim(json!({"duration_s":-1})),
            "duration_s",
        ),
        spec(
            "absurd duration",
            sim(json!({"duration_s":1e9})),
            "duration_s",
        ),
        spec("unknown model", sim(json!({"model":"xyz"})), "model"),
        spec(
            "unknown solver method",
            sim(json!({"solver":{"method":"euler"}})),
            "solver.method",
        ),
        spec(
            "step too large",
            sim(json!({"solver":{"step_s":1}})),
            "solver.step_s",
        ),
        spec(
            "output step tiny",
            sim(json!({"solver":{"output_step_s":1e-9}})),
            "solver.output_step_s",
        ),
        spec(
            "zero rtol",
            sim(json!({"solver":{"rtol":0}})),
            "solver.rtol",
        ),
        spec(
            "wheel load fraction > 1",
            sim(json!({"criteria":{"min_wheel_load_fraction":2}})),
            "criteria.min_wheel_load_fraction",
        ),
        spec(
            "negative rail length",
            sim(json!({"track":{"rail_length_ft":-39}})),
            "track.rail_length_ft",
        ),
        spec(
            "unknown track shape",
            sim(json!({"track":{"shape":"square"}})),
            "track.shape",
        ),
        spec(
            "unknown track field",
            sim(json!({"track":{"foo":1}})),
            "track.foo",
        ),
        spec(
            "unknown initial condition",
            sim(json!({"initial":"flying"})),
            "initial",
        ),
        spec(
            "explicit start state of the wrong length",
            sim(json!({"initial":{"x":[0.0, 1.0]}})),
            "initial.x",
        ),
        spec(
            "unknown MCM configuration in a start state",
            sim(json!({"initial":{"x":[0.0, 0.0, 0.0, 0.0, 0.0, 0.0], "configuration":"5c"}})),
            "initial.configuration",
        ),
        spec(
            "unknown SCM gib placement",
            sim(json!({"vehicle":{"scm_gib":"roof"}})),
            "vehicle.scm_gib",
        ),
        spec(
            "unknown friction law",
            sim(json!({"solver":{"friction":"sticky"}})),
            "solver.friction",
        ),
        spec(
            "negative settling time",
            sim(json!({"criteria":{"settle_s":-1}})),
            "criteria.settle_s",
        ),
        spec(
            "time_series not a bool",
            sim(json!({"time_series":"yes"})),
            "time_series",
        ),
        spec(
            "inverted speed range",
            sweep(json!({"speeds_mph":{"from":25,"to":8}})),
            "speeds_mph.to",
        ),
        spec(
            "zero speed step",
            sweep(json!({"speeds_mph":{"step":0}})),
            "speeds_mph.step",
        ),
        spec(
            "negative speed step",
            sweep(json!({"speeds_mph":{"step":-1}})),
            "speeds_mph.step",
        ),
        spec(
            "absurd speed grid",
            sweep(json!({"speeds_mph":{"from":1,"to":150,"step":1e-6}})),
            "speeds_mph.step",
        ),
        spec(
            "speed range missing step",
            json!({"kind":"sweep","speeds_mph":{"from":10,"to":12}}),
            "speeds_mph.step",
        ),
        spec(
            "speed range with extra field",
            sweep(json!({"speeds_mph":{"by":1}})),
            "speeds_mph.by",
        ),
        spec(
            "unknown sweep mode",
            sweep(json!({"mode":"sideways"})),
            "mode",
        ),
        spec(
            "zero block cycles",
            sweep(json!({"steady":{"block_cycles":0}})),
            "steady.block_cycles",
        ),
        spec(
            "max duration below min",
            sweep(json!({"steady":{"min_duration_s":20,"max_duration_s":5}})),
            "steady.max_duration_s",
        ),
        spec(
            "sensitivity without parameters",
            sens(json!({"parameters":null})),
            "parameters",
        ),
        spec(
            "unknown sensitivity parameter",
            sens(json!({"parameters":{"k":null,"warp":[1]}})),
            "parameters.warp",
        ),
        spec(
            "empty value list",
            sens(json!({"parameters":{"k":[]}})),
            "parameters.k",
        ),
        spec(
            "negative parameter value",
            sens(json!({"parameters":{"k":[-5]}})),
            "parameters.k[0]",
        ),
        spec(
            "odd morris levels",
            sens(json!({"morris":{"ranges":{"k":[30000,50000]},"levels":3}})),
            "morris.levels",
        ),
        spec(
            "too many morris trajectories",
            sens(json!({"morris":{"ranges":{"k":[30000,50000]},"trajectories":5000}})),
            "morris.trajectories",
        ),
        spec(
            "too few realizations",
            json!({"kind":"monte_carlo","speed_mph":15,"realizations":0}),
            "realizations",
        ),
        spec(
            "unknown track PSD field",
            json!({"kind":"stochastic","speed_mph":17,"track_psd":{"hh":1}}),
            "track_psd.hh",
        ),
        spec(
            "negative track roughness",
            json!({"kind":"stochastic","speed_mph":17,"track_psd":{"h":-1}}),
            "track_psd.h",
        ),
        spec(
            "both speed and speed range",
            json!({"kind":"stochastic","speed_mph":17,"speeds_mph":{"from":5,"to":6,"step":1}}),
            "speeds_mph",
        ),
        spec(
            "stochastic optimize without evaluations",
            json!({"kind":"stochastic_optimize","speed_mph":17,"max_evaluations":0}),
            "max_evaluations",
        ),
        spec(
            "optimize without design",
            opt(json!({"design":null})),
            "design",
        ),
        spec(
            "inverted design bounds",
            opt(json!({"design":{"k":[50000,30000]}})),
            "design.k",
        ),
        spec(
            "zero evaluations",
            opt(json!({"max_evaluations":0})),
            "max_evaluations",
        ),
        spec("too many starts", opt(json!({"starts":1000})), "starts"),
        spec("unknown preset", opt(json!({"preset":"group9"})), "preset"),
        spec(
            "negative evaluations",
            opt(json!({"max_evaluations":-3})),
            "max_evaluations",
        ),
        // The curve objective's own checks (study/optimize/curve.rs): each spec is valid
        // for `objective: "worst_stable_amplitude"` (scm, a 0.01–5 mph step) but for
        // the one field.
        Case {
            message: "supports the scm",
            ..spec(
                "curve objective on the mcm",
                opt(json!({"objective":"worst_stable_amplitude","model":"mcm"})),
                "model",
            )
        },
        Case {
            message: "between 0.01 and 5",
            ..spec(
                "curve objective speed step above 5 mph",
                opt(
                    json!({"objective":"worst_stable_amplitude","model":"scm","speeds_mph":{"step":6}}),
                ),
                "speeds_mph.step",
            )
        },
        Case {
            message: "between 0.01 and 5",
            ..spec(
                "curve objective speed step below 0.01 mph",
                opt(
                    json!({"objective":"worst_stable_amplitude","model":"scm","speeds_mph":{"step":0.005}}),
                ),
                "speeds_mph.step",
            )
        },
        spec(
            "study above the service's size limit",
            opt(
                json!({"speeds_mph":{"from":8,"to":25,"step":0.5},"starts":10,"max_evaluations":1000}),
            ),
            "max_evaluations",
        ),
        spec(
            "sensitivity above the size limit",
            sens(
                json!({"speeds_mph":{"from":8,"to":25,"step":0.25},"morris":{"ranges":{"k":[30000,50000],"k_h":[20000,40000],"c_t":[0,500],"f_t":[6000,12000]},"trajectories":1000}}),
            ),
            "morris.trajectories",
        ),
    ];
    // Wrong content types: 415.
    for (name, ct) in [
        ("text/plain content type", Some("text/plain")),
        ("xml content type", Some("application/xml")),
        (
            "form content type",
            Some("application/x-www-form-urlencoded"),
        ),
        ("no content type", None),
    ] {
        cases.push(Case {
            name,
            content_type: ct,
            status: 415,
            field: "Content-Type",
            ..post("", &quick_spec().to_string(), 0, "")
        });
    }
    // Bodies past the 1 MiB limit: 413.
    let huge = format!(
        r#"{{"kind":"simulate","speed_mph":15,"pad":"{}"}}"#,
        "x".repeat(2 << 20)
    );
    cases.push(post("huge body", &huge, 413, ""));
    let huge_array = format!("[{}0]", "0,".repeat(1 << 20));
    cases.push(post("huge array body", &huge_array, 413, ""));
    cases.push(Case {
        headers: vec![("idempotency-key", "k".repeat(300))],
        ..post(
            "idempotency key too long",
            &quick_spec().to_string(),
            400,
            "Idempotency-Key",
        )
    });
    // Bad query parameters: 400.
    cases.push(get(
        "unknown status filter",
        "/v1/studies?status=bogus",
        "status",
    ));
    cases.push(get("zero page size", "/v1/studies?limit=0", "limit"));
    cases.push(get(
        "page size not a number",
        "/v1/studies?limit=abc",
        "limit",
    ));
    cases.push(get(
        "page size too large",
        "/v1/studies?limit=100000",
        "limit",
    ));
    cases.push(get("bad cursor", "/v1/studies?cursor=xyz", "cursor"));
    cases.push(get(
        "unknown kind filter",
        "/v1/studies?kind=teleport",
        "kind",
    ));
    cases.push(get(
        "unknown result format",
        "/v1/studies/00000000-0000-0000-0000-000000000000/result?format=xml",
        "format",
    ));
    cases
}

#[tokio::test]
async fn every_bad_request_gets_the_right_4xx_naming_the_field() {
    let s = TestServer::spawn().await;
    let cases = corpus();
    assert!(cases.len() >= 50, "only {} cases", cases.len());
    let mut failures = Vec::new();
    for c in &cases {
        let mut b = s.req(c.method.clone(), &c.path);
        if let Some(ct) = c.content_type {
            b = b.header("content-type", ct);
        }
        for (k, v) in &c.headers {
            b = b.header(*k, v);
        }
        if let Some(body) = &c.body {
            b = b.body(body.clone());
        }
        let r = b.send().await.expect("send");
        let status = r.status().as_u16();
        let ct = r
            .headers()
            .get("content-type")
            .and_then(|v| v.to_str().ok())
            .unwrap_or("")
            .to_string();
        let body: Value = r.json().await.unwrap_or(Value::Null);
        let ok = status == c.status
            && ct == "application/problem+json"
            && body["status"] == c.status
            && body["title"].is_string()
            && body["detail"].is_string()
            && body["type"].is_string()
            && body["errors"].as_array().is_some_and(|a| {
                a.iter().any(|e| {
                    e["field"] == c.field
                        && e["message"].as_str().is_some_and(|m| m.contains(c.message))
                })
            })
            && body["errors"].as_array().is_some_and(|a| {
                a.iter()
                    .all(|e| e["message"].as_str().is_some_and(|m| !m.is_empty()))
            });
        if !ok {
            failures.push(format!(
                "{}: expected {} naming `{}` (message with {:?}), got {status} {ct} {body}",
                c.name, c.status, c.field, c.message
            ));
        }
    }
    assert!(
        failures.is_empty(),
        "{} failures:\n{}",
        failures.len(),
        failures.join("\n")
    );

    // Still healthy, nothing was created, and a good spec still runs.
    assert_eq!(s.get("/healthz").await.status(), 200);
    assert_eq!(s.get("/readyz").await.status(), 200);
    let list = s.get_json("/v1/studies").await;
    assert_eq!(list["items"].as_array().unwrap().len(), 0);
    let id = s.submit_ok(&quick_spec()).await;
    let st = s
        .wait_terminal(&id, std::time::Duration::from_secs(30))
        .await;
    assert_eq!(st["status"], "succeeded");
}

#[tokio::test]
async fn unknown_routes_and_methods_are_problems_too() {
    let s = TestServer::spawn().await;
    let r = s.get("/v2/nothing").await;
    assert_eq!(r.status(), 404);
    assert_eq!(r.headers()["content-type"], "application/problem+json");
    let r = s.req(Method::PUT, "/v1/studies").send().await.unwrap();
    assert_eq!(r.status(), 405);
    assert_eq!(r.headers()["content-type"], "application/problem+json");
}
