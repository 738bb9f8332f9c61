use std::time::Duration;

use serde_json::json;

use crate::helpers::{quick_spec, Options, TestServer};

fn medium_spec() -> serde_json::Value {
    json!({"kind":"sweep","model":"scm","speeds_mph":{"from":8,"to":25,"step":0.1},"duration_s":20})
}

#[tokio::test]
async fn a_study_running_when_the_server_is_killed_completes_after_restart() {
    let mut s = TestServer::spawn().await;
    let dir = s.dir.clone();
    let id = s.submit_ok(&medium_spec()).await;
    // A quick study submitted behind the sweep is not starved by the sweep's chunks: it
    // finishes while the sweep runs, and survives the restart.
    let queued = s.submit_ok(&quick_spec()).await;
    let q = s.wait_terminal(&queued, Duration::from_secs(20)).await;
    assert_eq!(q["status"], "succeeded");
    s.wait_for(&id, Duration::from_secs(20), |st| {
        st["status"] == "running" && st["progress"]["done"].as_u64().unwrap_or(0) > 0
    })
    .await;
    s.kill9();

    let s2 = TestServer::spawn_with(Options {
        dir: Some(dir),
        ..Default::default()
    })
    .await;
    let done = s2.wait_terminal(&id, Duration::from_secs(90)).await;
    assert_eq!(done["status"], "succeeded", "{done}");
    assert_eq!(done["attempts"], 2);
    let result = s2.get_json(&format!("/v1/studies/{id}/result")).await;
    assert_eq!(result["kind"], "sweep");
    let q = s2.wait_terminal(&queued, Duration::from_secs(30)).await;
    assert_eq!(q["status"], "succeeded");
    let metrics = s2.get("/metrics").await.text().await.unwrap();
    assert!(
        metrics.contains("rockstudy_requeued_on_start_total 1"),
        "{metrics}"
    );
}

#[tokio::test]
async fn a_study_out_of_attempts_fails_with_the_reason() {
    let mut s = TestServer::spawn_with(Options {
        extra: vec!["--max-attempts".into(), "1".into()],
        ..Default::default()
    })
    .await;
    let dir = s.dir.clone();
    let id = s.submit_ok(&medium_spec()).await;
    s.wait_for(&id, Duration::from_secs(20), |st| st["status"] == "running")
        .await;
    s.kill9();
    let s2 = TestServer::spawn_with(Options {
        dir: Some(dir),
        extra: vec!["--max-attempts".into(), "1".into()],
        ..Default::default()
    })
    .await;
    let st = s2.study(&id).await;
    assert_eq!(st["status"], "failed");
    assert_eq!(st["attempts"], 1);
    assert!(
        st["error"]
            .as_str()
            .unwrap()
            .contains("gave up after 1 attempts"),
        "{st}"
    );
}

#[tokio::test]
async fn sigterm_stops_gracefully_and_the_interrupted_study_is_rerun() {
    let mut s = TestServer::spawn().await;
    let dir = s.dir.clone();
    let id = s.submit_ok(&medium_spec()).await;
    s.wait_for(&id, Duration::from_secs(20), |st| st["status"] == "running")
        .await;
    let status = s.terminate();
    assert!(status.success(), "{status:?}\n{}", s.log());
    let s2 = TestServer::spawn_with(Options {
        dir: Some(dir),
        ..Default::default()
    })
    .await;
    assert!(s.log().contains("server shutting down"), "{}", s.log());
    // The interrupted run is not counted: the rerun is attempt 1.
    let done = s2.wait_terminal(&id, Duration::from_secs(60)).await;
    assert_eq!(done["status"], "succeeded", "{done}");
    assert_eq!(done["attempts"], 1);
}
