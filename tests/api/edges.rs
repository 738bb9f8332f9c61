//! Edges of the contract: arrays where an object is due, idempotency by meaning,
//! content negotiation, header problems, huge numbers, the dashboard's security
//! headers, host names in `--addr`.

use std::time::Duration;

use serde_json::{json, Value};

use crate::helpers::{quick_spec, Options, TestServer};

async fn problem(r: reqwest::Response) -> (u16, Value) {
    let status = r.status().as_u16();
    (status, r.json().await.unwrap_or(Value::Null))
}

#[tokio::test]
async fn a_speed_range_given_as_an_array_is_refused_naming_the_field() {
    let s = TestServer::spawn().await;
    for spec in [
        json!({"kind":"sweep","speeds_mph":[10,11,12]}),
        json!({"kind":"sensitivity","speeds_mph":[10,20,1],"parameters":{"k":[40000]}}),
        json!({"kind":"stochastic","speeds_mph":[10,20,1]}),
    ] {
        let (status, p) = problem(s.submit(&spec).await).await;
        assert_eq!(status, 422, "{spec}: {p}");
        assert_eq!(p["errors"][0]["field"], "speeds_mph", "{p}");
        let m = p["errors"][0]["message"].as_str().unwrap();
        assert!(m.contains("sequence") && m.contains("object"), "{m}");
    }
    // The object form still works.
    s.submit_ok(&json!({"kind":"sweep","speeds_mph":{"from":10,"to":12,"step":1},"duration_s":1}))
        .await;
}

#[tokio::test]
async fn the_same_key_with_15_and_15_point_0_is_the_same_study() {
    let s = TestServer::spawn().await;
    let a = s
        .submit_keyed(
            &json!({"kind":"simulate","speed_mph":15,"duration_s":1}),
            "k-15",
        )
        .await;
    assert_eq!(a.status(), 202);
    let a: Value = a.json().await.unwrap();
    // Same meaning, other text: 15.0, keys reordered, a default spelled out.
    let b = s
        .submit_keyed(
            &json!({"duration_s":1.0,"speed_mph":15.0,"kind":"simulate","model":"mcm"}),
            "k-15",
        )
        .await;
    assert_eq!(b.status(), 202);
    assert_eq!(b.headers()["idempotent-replayed"], "true");
    let b: Value = b.json().await.unwrap();
    assert_eq!(a["id"], b["id"]);
    // Another meaning is still a conflict.
    let (status, p) = problem(
        s.submit_keyed(
            &json!({"kind":"simulate","speed_mph":16,"duration_s":1}),
            "k-15",
        )
        .await,
    )
    .await;
    assert_eq!(status, 422, "{p}");
}

#[tokio::test]
async fn accept_text_star_gets_the_csv_and_q_values_are_weighed() {
    let s = TestServer::spawn().await;
    let id = s
        .submit_ok(
            &json!({"kind":"sweep","speeds_mph":{"from":10,"to":12,"step":1},"duration_s":1}),
        )
        .await;
    s.wait_terminal(&id, Duration::from_secs(30)).await;
    let get = |accept: &'static str| {
        let path = format!("/v1/studies/{id}/result");
        let s = &s;
        async move {
            let r = s
                .req(reqwest::Method::GET, &path)
                .header("accept", accept)
                .send()
                .await
                .unwrap();
            let ct = r.headers()["content-type"].to_str().unwrap().to_string();
            (r.status().as_u16(), ct)
        }
    };
    let (st, ct) = get("text/*").await;
    assert_eq!((st, ct.starts_with("text/csv")), (200, true), "{ct}");
    let (st, ct) = get("text/csv;q=0.2, application/json;q=0.9").await;
    assert_eq!((st, ct.as_str()), (200, "application/json"));
    let (st, _) = get("image/png").await;
    assert_eq!(st, 406);
}

#[tokio::test]
async fn a_bad_idempotency_key_is_reported_as_a_header() {
    let s = TestServer::spawn().await;
    let (status, p) = problem(s.submit_keyed(&quick_spec(), &"k".repeat(300)).await).await;
    assert_eq!(status, 400);
    assert!(p["type"].as_str().unwrap().ends_with("bad-header"), "{p}");
    assert_eq!(p["title"], "Invalid header");
    let detail = p["detail"].as_str().unwrap();
    assert!(detail.starts_with("header `Idempotency-Key`"), "{detail}");
    assert!(!detail.contains("query"), "{detail}");
    assert_eq!(p["errors"][0]["field"], "Idempotency-Key");
}

#[tokio::test]
async fn huge_numbers_in_range_errors_are_printed_compactly() {
    let s = TestServer::spawn().await;
    let body = format!(
        r#"{{"kind":"simulate","speed_mph":1{},"duration_s":1}}"#,
        "0".repeat(300)
    );
    let r = s
        .req(reqwest::Method::POST, "/v1/studies")
        .header("content-type", "application/json")
        .body(body)
        .send()
        .await
        .unwrap();
    let (status, p) = problem(r).await;
    assert_eq!(status, 422);
    let m = p["errors"][0]["message"].as_str().unwrap();
    assert_eq!(m, "must be between 0.5 and 150, got 1e300");
    assert!(p["detail"].as_str().unwrap().len() < 100, "{p}");
}

#[tokio::test]
async fn the_dashboard_cannot_be_framed_and_runs_only_its_own_code() {
    let s = TestServer::spawn().await;
    let r = s.get("/").await;
    assert_eq!(r.status(), 200);
    let h = r.headers();
    assert_eq!(h["x-frame-options"], "DENY");
    assert_eq!(h["x-content-type-options"], "nosniff");
    let csp = h["content-security-policy"].to_str().unwrap();
    for directive in [
        "default-src 'none'",
        "script-src 'self'",
        "frame-ancestors 'none'",
        "connect-src 'self'",
    ] {
        assert!(csp.contains(directive), "{csp}");
    }
    assert!(!csp.contains("unsafe-inline"), "{csp}");
}

#[tokio::test]
async fn a_host_name_is_accepted_in_addr() {
    let s = TestServer::spawn_with(Options {
        addr: Some("localhost:0".into()),
        ..Default::default()
    })
    .await;
    assert!(s.base.starts_with("http://127.0.0.1:"), "{}", s.base);
    assert_eq!(s.get("/healthz").await.status(), 200);
}
