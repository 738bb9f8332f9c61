use std::time::{Duration, Instant};

use reqwest::Method;
use serde_json::Value;

use crate::helpers::{long_spec, quick_spec, Options, TestServer};

#[tokio::test]
async fn cancelling_a_running_sweep_stops_it_within_two_seconds() {
    let s = TestServer::spawn().await;
    let id = s.submit_ok(&long_spec()).await;
    s.wait_for(&id, Duration::from_secs(20), |st| {
        st["status"] == "running" && st["progress"]["done"].as_u64().unwrap_or(0) > 0
    })
    .await;
    let t0 = Instant::now();
    let r = s
        .req(Method::POST, &format!("/v1/studies/{id}/cancel"))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 202);
    let body: Value = r.json().await.unwrap();
    assert_eq!(body["cancel_requested"], true);
    let done = s.wait_terminal(&id, Duration::from_secs(5)).await;
    assert_eq!(done["status"], "cancelled", "{done}");
    assert!(t0.elapsed() < Duration::from_secs(2), "{:?}", t0.elapsed());
    assert!(done["finished_at"].is_string());
    let r = s.get(&format!("/v1/studies/{id}/result")).await;
    assert_eq!(r.status(), 409);
    // Cancelling again changes nothing.
    let again: Value = s
        .req(Method::POST, &format!("/v1/studies/{id}/cancel"))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(again["status"], "cancelled");
}

#[tokio::test]
async fn a_queued_study_is_cancelled_at_once_and_never_runs() {
    let s = TestServer::spawn_with(Options {
        workers: Some(1),
        // No quick lane: the quick study has to wait behind the long one.
        extra: vec!["--quick-slots".into(), "0".into()],
        ..Default::default()
    })
    .await;
    let long = s.submit_ok(&long_spec()).await;
    let queued = s.submit_ok(&quick_spec()).await;
    let body: Value = s
        .req(Method::POST, &format!("/v1/studies/{queued}/cancel"))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(body["status"], "cancelled");
    assert!(body["started_at"].is_null());
    s.req(Method::DELETE, &format!("/v1/studies/{long}"))
        .send()
        .await
        .unwrap();
    tokio::time::sleep(Duration::from_millis(500)).await;
    let st = s.study(&queued).await;
    assert_eq!(st["status"], "cancelled");
    assert_eq!(st["attempts"], 0);
    // A second cancel changes nothing and is not counted again.
    s.req(Method::POST, &format!("/v1/studies/{queued}/cancel"))
        .send()
        .await
        .unwrap();
    let metrics = s.get("/metrics").await.text().await.unwrap();
    assert!(
        metrics.contains("rockstudy_studies_cancelled_total 1\n"),
        "{metrics}"
    );
}

#[tokio::test]
async fn a_study_past_the_time_limit_fails_with_time_limit() {
    let s = TestServer::spawn_with(Options {
        extra: vec!["--time-limit-s".into(), "1".into()],
        ..Default::default()
    })
    .await;
    let id = s.submit_ok(&long_spec()).await;
    let done = s.wait_terminal(&id, Duration::from_secs(10)).await;
    assert_eq!(done["status"], "failed");
    assert!(
        done["error"].as_str().unwrap().starts_with("time limit"),
        "{done}"
    );
    let metrics = s.get("/metrics").await.text().await.unwrap();
    assert!(
        metrics.contains("rockstudy_studies_failed_total 1"),
        "{metrics}"
    );
}

#[tokio::test]
async fn an_event_stream_ends_with_cancelled_and_a_deleted_study_ends_its_stream() {
    let s = TestServer::spawn().await;
    let id = s.submit_ok(&long_spec()).await;
    s.wait_for(&id, Duration::from_secs(20), |st| st["status"] == "running")
        .await;
    let stream = s.get(&format!("/v1/studies/{id}/events")).await;
    s.req(Method::POST, &format!("/v1/studies/{id}/cancel"))
        .send()
        .await
        .unwrap();
    let text = tokio::time::timeout(Duration::from_secs(3), stream.text())
        .await
        .expect("the stream ends soon after cancel")
        .unwrap();
    let last: Value = text
        .lines()
        .rev()
        .find_map(|l| l.strip_prefix("data: "))
        .and_then(|d| serde_json::from_str(d).ok())
        .unwrap_or_default();
    assert_eq!(last["status"], "cancelled", "{text}");

    let other = s.submit_ok(&long_spec()).await;
    s.wait_for(&other, Duration::from_secs(20), |st| {
        st["status"] == "running"
    })
    .await;
    let stream = s.get(&format!("/v1/studies/{other}/events")).await;
    let r = s
        .req(Method::DELETE, &format!("/v1/studies/{other}"))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 204);
    let text = tokio::time::timeout(Duration::from_secs(3), stream.text())
        .await
        .expect("the stream ends on delete")
        .unwrap();
    assert!(text.contains("event: deleted"), "{text}");
    // The worker is free again.
    let q = s.submit_ok(&quick_spec()).await;
    let st = s.wait_terminal(&q, Duration::from_secs(10)).await;
    assert_eq!(st["status"], "succeeded");
}

#[tokio::test]
async fn the_size_limits_are_configurable() {
    let s = TestServer::spawn_with(Options {
        extra: vec![
            "--result-limit-bytes".into(),
            "200".into(),
            "--max-simulations".into(),
            "5".into(),
        ],
        ..Default::default()
    })
    .await;
    let id = s.submit_ok(&quick_spec()).await;
    let st = s.wait_terminal(&id, Duration::from_secs(10)).await;
    assert_eq!(st["status"], "failed");
    assert!(
        st["error"]
            .as_str()
            .unwrap()
            .starts_with("result too large"),
        "{st}"
    );
    let r = s
        .submit(&serde_json::json!({"kind":"sweep","speeds_mph":{"from":10,"to":19,"step":1},"duration_s":1}))
        .await;
    assert_eq!(r.status(), 422);
    let p: Value = r.json().await.unwrap();
    assert_eq!(p["errors"][0]["field"], "speeds_mph");
    assert!(p["detail"].as_str().unwrap().contains("at most 5"), "{p}");
}
