use std::sync::Arc;
use std::time::Duration;

use serde_json::Value;

use crate::helpers::{long_spec, quick_spec, Options, TestServer};

#[tokio::test]
async fn two_hundred_concurrent_submissions_all_succeed() {
    let s = Arc::new(TestServer::spawn().await);
    let mut tasks = Vec::new();
    for client in 0..8 {
        let s = s.clone();
        tasks.push(tokio::spawn(async move {
            let mut ids = Vec::new();
            let mut handles = Vec::new();
            for i in 0..25 {
                let s = s.clone();
                handles.push(tokio::spawn(async move {
                    let r = s
                        .req(reqwest::Method::POST, "/v1/studies")
                        .header("idempotency-key", format!("c{client}-{i}"))
                        .json(&quick_spec())
                        .send()
                        .await
                        .expect("send");
                    let status = r.status();
                    let body: Value = r.json().await.expect("json");
                    assert_eq!(status, 202, "{body}");
                    body["id"].as_str().unwrap().to_string()
                }));
            }
            for h in handles {
                ids.push(h.await.expect("task"));
            }
            ids
        }));
    }
    let mut ids = Vec::new();
    for t in tasks {
        ids.extend(t.await.expect("client"));
    }
    assert_eq!(ids.len(), 200);
    let mut unique = ids.clone();
    unique.sort();
    unique.dedup();
    assert_eq!(unique.len(), 200);
    for id in &ids {
        let st = s.wait_terminal(id, Duration::from_secs(60)).await;
        assert_eq!(st["status"], "succeeded", "{st}");
    }
    let metrics = s.get("/metrics").await.text().await.unwrap();
    assert!(
        metrics.contains("rockstudy_studies_succeeded_total 200"),
        "{metrics}"
    );
    assert!(metrics.contains("rockstudy_queue_depth 0"));
    let log = s.log();
    assert!(!log.contains("database is locked"), "{log}");
}

#[tokio::test]
async fn a_full_queue_answers_429_with_retry_after() {
    let s = TestServer::spawn_with(Options {
        workers: Some(1),
        // The queue limit counts queued studies; without a quick lane the quick ones
        // below wait behind the running sweep.
        extra: vec![
            "--queue-limit".into(),
            "2".into(),
            "--quick-slots".into(),
            "0".into(),
        ],
        ..Default::default()
    })
    .await;
    let running = s.submit_ok(&long_spec()).await;
    s.wait_for(&running, Duration::from_secs(20), |st| {
        st["status"] == "running"
    })
    .await;
    s.submit_ok(&quick_spec()).await;
    s.submit_ok(&quick_spec()).await;
    let r = s.submit(&quick_spec()).await;
    assert_eq!(r.status(), 429);
    assert!(
        r.headers()["retry-after"]
            .to_str()
            .unwrap()
            .parse::<u64>()
            .unwrap()
            > 0
    );
    let p: Value = r.json().await.unwrap();
    assert_eq!(p["status"], 429);
    s.req(
        reqwest::Method::POST,
        &format!("/v1/studies/{running}/cancel"),
    )
    .send()
    .await
    .unwrap();
}
