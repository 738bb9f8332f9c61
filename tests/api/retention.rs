//! Retention: ended studies older than `--retain-days` are deleted with their results
//! and chunks, queued and running ones never; counted in `/metrics`.

use std::time::{Duration, Instant};

use serde_json::json;

use crate::helpers::{quick_spec, Options, TestServer};

#[tokio::test]
async fn ended_studies_past_the_retention_age_are_deleted_and_counted() {
    // 0.00003 days = 2.6 s; a pass every 0.3 s.
    let s = TestServer::spawn_with(Options {
        extra: ["--retain-days", "0.00003", "--retain-check-s", "0.3"]
            .iter()
            .map(|s| s.to_string())
            .collect(),
        ..Default::default()
    })
    .await;
    let ended = s.submit_ok(&quick_spec()).await;
    s.wait_terminal(&ended, Duration::from_secs(30)).await;
    let running = s
        .submit_ok(&json!({"kind":"sweep","model":"scm","speeds_mph":{"from":5,"to":25,"step":0.2},"duration_s":600,"solver":{"step_s":1e-5}}))
        .await;
    let deadline = Instant::now() + Duration::from_secs(15);
    loop {
        let r = s.get(&format!("/v1/studies/{ended}")).await;
        if r.status() == 404 {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "the ended study was never deleted"
        );
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    assert_eq!(
        s.get(&format!("/v1/studies/{ended}/result")).await.status(),
        404
    );
    assert_eq!(
        s.get(&format!("/v1/studies/{ended}/chunks")).await.status(),
        404
    );
    // Not ended: kept, however old.
    tokio::time::sleep(Duration::from_secs(3)).await;
    assert_eq!(s.study(&running).await["status"], "running");
    let text = s.get("/metrics").await.text().await.unwrap();
    assert!(
        text.contains("rockstudy_retention_deleted_total{reason=\"age\"} 1"),
        "{text}"
    );
    assert!(text.contains("rockstudy_stored_bytes "), "{text}");
    s.req(
        reqwest::Method::POST,
        &format!("/v1/studies/{running}/cancel"),
    )
    .send()
    .await
    .unwrap();
}
