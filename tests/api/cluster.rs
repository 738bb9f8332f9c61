//! Scale-out on a real PostgreSQL server: API and worker nodes as separate processes on
//! one shared database (a scratch database per test; see `store::testing`). They are
//! `#[ignore]`d, so a plain `cargo test` never counts them as passed without a server;
//! `.ci/run` runs them (`cargo test --release --test api -- --ignored cluster:: ...`),
//! and without a server they fail.

use std::collections::BTreeSet;
use std::time::{Duration, Instant};

use serde_json::{json, Value};

use crate::helpers::{Options, Scratch, TestServer, WorkerProc};

/// An API node on `db` with `workers` compute slots of its own.
async fn api_node(db: &Scratch, workers: usize, extra: &[&str]) -> TestServer {
    TestServer::spawn_with(Options {
        db: Some(db.url.clone()),
        workers: Some(workers),
        extra: extra.iter().map(|s| s.to_string()).collect(),
        ..Default::default()
    })
    .await
}

/// The CLI's result for `spec` (a single process, no database).
fn cli_result(spec: &Value) -> Value {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("spec.json");
    std::fs::write(&path, spec.to_string()).expect("write spec");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_rockstudy"))
        .arg("run")
        .arg(&path)
        .output()
        .expect("rockstudy run");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("result json")
}

async fn result(s: &TestServer, id: &str) -> Value {
    let r = s.get(&format!("/v1/studies/{id}/result")).await;
    assert_eq!(r.status(), 200);
    r.json().await.expect("json")
}

async fn chunks(s: &TestServer, id: &str) -> Vec<Value> {
    s.get_json(&format!("/v1/studies/{id}/chunks")).await["chunks"]
        .as_array()
        .cloned()
        .unwrap_or_default()
}

fn transient_sweep(model: &str, step: f64, duration_s: f64) -> Value {
    json!({"kind": "sweep", "model": model, "speeds_mph": {"from": 8, "to": 25, "step": step},
           "duration_s": duration_s})
}

#[tokio::test]
#[ignore = "needs PostgreSQL; run by .ci/run"]
async fn the_full_study_lifecycle_runs_on_postgres() {
    let db = Scratch::new().await;
    let s = api_node(&db, 2, &["--lease-s", "2", "--chunk-size", "6"]).await;

    // A single run and a fanned-out sweep run to completion.
    let quick = s
        .submit_ok(&json!({"kind":"simulate","model":"mcm","speed_mph":15,"duration_s":2}))
        .await;
    let spec = transient_sweep("mcm", 1.0, 4.0);
    let sweep = s.submit_ok(&spec).await;
    for id in [&quick, &sweep] {
        let st = s.wait_terminal(id, Duration::from_secs(60)).await;
        assert_eq!(st["status"], "succeeded", "{st}");
        assert_eq!(st["progress"]["done"], st["progress"]["total"]);
        assert!(st["node"].is_string(), "{st}");
    }
    assert_eq!(result(&s, &quick).await["kind"], "simulate");
    assert_eq!(result(&s, &sweep).await, cli_result(&spec));
    let parts = chunks(&s, &sweep).await;
    // 18 speeds over 2 slots: chunks of min(6, ⌈18 / (2·2)⌉) = 5.
    assert_eq!(parts.len(), 4, "{parts:?}");
    let sims: Vec<u64> = parts
        .iter()
        .map(|c| c["simulations"].as_u64().unwrap())
        .collect();
    assert_eq!(sims, vec![5, 5, 5, 3]);
    assert!(parts
        .iter()
        .all(|c| c["status"] == "done" && c["attempts"] == 1));

    // Idempotent resubmission, list filters, cancel and delete.
    let keyed = |k: &str| {
        s.req(reqwest::Method::POST, "/v1/studies")
            .header("Idempotency-Key", k)
            .json(&transient_sweep("scm", 0.05, 30.0))
    };
    let a: Value = keyed("k1").send().await.unwrap().json().await.unwrap();
    let b = keyed("k1").send().await.unwrap();
    assert_eq!(b.headers()["idempotent-replayed"], "true");
    let b: Value = b.json().await.unwrap();
    let long = a["id"].as_str().unwrap().to_string();
    assert_eq!(b["id"], a["id"]);
    s.wait_for(&long, Duration::from_secs(30), |st| {
        st["status"] == "running"
    })
    .await;
    let r = s
        .req(reqwest::Method::POST, &format!("/v1/studies/{long}/cancel"))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 202);
    let st = s.wait_terminal(&long, Duration::from_secs(10)).await;
    assert_eq!(st["status"], "cancelled", "{st}");
    assert!(chunks(&s, &long)
        .await
        .iter()
        .all(|c| c["status"] != "queued" && c["status"] != "running"));
    let page = s.get_json("/v1/studies?status=succeeded&limit=10").await;
    assert_eq!(page["items"].as_array().unwrap().len(), 2, "{page}");
    let r = s
        .req(reqwest::Method::DELETE, &format!("/v1/studies/{quick}"))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 204);
    assert_eq!(s.get(&format!("/v1/studies/{quick}")).await.status(), 404);

    // The node registry and the metrics.
    let nodes = s.get_json("/v1/nodes").await;
    let nodes = nodes["nodes"].as_array().unwrap();
    assert_eq!(nodes.len(), 1, "{nodes:?}");
    assert_eq!(nodes[0]["role"], "api+worker");
    assert_eq!(nodes[0]["state"], "alive");
    assert_eq!(nodes[0]["slots"], 2);
    let metrics = s.get("/metrics").await.text().await.unwrap();
    assert!(
        metrics.contains("rockstudy_nodes{state=\"alive\"} 1"),
        "{metrics}"
    );
    assert!(metrics.contains("rockstudy_cluster_slots 2"), "{metrics}");
    assert!(
        metrics.contains("rockstudy_chunks{status=\"done\"}"),
        "{metrics}"
    );
}

#[tokio::test]
#[ignore = "needs PostgreSQL; run by .ci/run"]
async fn three_worker_processes_share_one_large_sweep_and_run_every_chunk_once() {
    let db = Scratch::new().await;
    let api = api_node(&db, 0, &["--lease-s", "5"]).await;
    let flags = ["--lease-s", "5", "--chunk-size", "8"];
    let mut workers = Vec::new();
    for _ in 0..3 {
        workers.push(WorkerProc::spawn(&db.url, api.dir.path(), 1, &flags).await);
    }
    let spec = transient_sweep("scm", 0.05, 10.0);
    let id = api.submit_ok(&spec).await;
    // The API node computes nothing, yet its event stream follows the workers' progress.
    let stream = api.get(&format!("/v1/studies/{id}/events")).await;
    let events =
        tokio::spawn(
            async move { tokio::time::timeout(Duration::from_secs(120), stream.text()).await },
        );
    let st = api.wait_terminal(&id, Duration::from_secs(120)).await;
    assert_eq!(st["status"], "succeeded", "{st}");
    assert_eq!(st["attempts"], 1);
    let text = events.await.unwrap().expect("stream ended").unwrap();
    // Some event (a `progress`, or a `state` re-read from the database) showed the study
    // part-way, and the last one is the success.
    let partial = text
        .lines()
        .filter_map(|l| l.strip_prefix("data: "))
        .filter_map(|d| serde_json::from_str::<Value>(d).ok())
        .any(|d| {
            // `progress` events carry {done, total}; `state` events nest them.
            let p = if d["progress"].is_object() {
                &d["progress"]
            } else {
                &d
            };
            p["done"].as_u64().is_some_and(|n| n > 0) && p["done"] != p["total"]
        });
    assert!(partial, "{text}");
    let last = text.lines().rfind(|l| l.starts_with("data: ")).unwrap();
    assert!(last.contains("\"status\":\"succeeded\""), "{text}");

    let parts = chunks(&api, &id).await;
    let total: u64 = parts
        .iter()
        .map(|c| c["simulations"].as_u64().unwrap())
        .sum();
    assert_eq!(total, 341, "every speed in exactly one chunk");
    assert_eq!(parts.len(), 43);
    for c in &parts {
        assert_eq!(c["status"], "done", "{c}");
        assert_eq!(c["attempts"], 1, "run exactly once: {c}");
        assert_eq!(c["done"], c["simulations"], "{c}");
    }
    let ran_on: BTreeSet<&str> = parts.iter().filter_map(|c| c["node"].as_str()).collect();
    let ids: BTreeSet<&str> = workers.iter().map(|w| w.id.as_str()).collect();
    assert_eq!(ran_on, ids, "all three workers took chunks");

    let nodes = api.get_json("/v1/nodes").await;
    let roles: Vec<&str> = nodes["nodes"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|n| n["state"] == "alive")
        .map(|n| n["role"].as_str().unwrap())
        .collect();
    assert_eq!(roles.iter().filter(|r| **r == "worker").count(), 3);
    assert_eq!(roles.iter().filter(|r| **r == "api").count(), 1);

    // The same numbers as one process computing the whole sweep.
    assert_eq!(result(&api, &id).await, cli_result(&spec));

    // A worker stopped with SIGTERM says so in the registry.
    assert!(workers[0].terminate().success(), "{}", workers[0].log());
    let nodes = api.get_json("/v1/nodes").await;
    let w0 = nodes["nodes"]
        .as_array()
        .unwrap()
        .iter()
        .find(|n| n["id"] == workers[0].id.as_str())
        .cloned()
        .unwrap();
    assert_eq!(w0["state"], "stopped", "{w0}");
}

#[tokio::test]
#[ignore = "needs PostgreSQL; run by .ci/run"]
async fn a_worker_killed_mid_chunk_has_its_chunk_finished_by_another_node_after_its_lease_expires()
{
    let db = Scratch::new().await;
    let api = api_node(&db, 0, &["--lease-s", "1.5"]).await;
    let flags = ["--lease-s", "1.5", "--chunk-size", "12"];
    let mut a = WorkerProc::spawn(&db.url, api.dir.path(), 1, &flags).await;
    let spec = json!({"kind": "sweep", "model": "scm",
        "speeds_mph": {"from": 10, "to": 21.5, "step": 0.5}, "duration_s": 40});
    let id = api.submit_ok(&spec).await;
    // Wait until A holds a chunk that has started, then kill it without a goodbye.
    let deadline = Instant::now() + Duration::from_secs(60);
    let victim = loop {
        let parts = chunks(&api, &id).await;
        if let Some(c) = parts.iter().find(|c| c["status"] == "running") {
            break c["index"].as_u64().unwrap();
        }
        assert!(Instant::now() < deadline, "no chunk ever ran: {parts:?}");
        tokio::time::sleep(Duration::from_millis(20)).await;
    };
    a.kill9();
    let nodes = api.get_json("/v1/nodes").await;
    assert!(
        nodes["nodes"]
            .as_array()
            .unwrap()
            .iter()
            .any(|n| n["id"] == a.id.as_str() && !n["chunks"].as_array().unwrap().is_empty()),
        "the killed node still holds its chunk: {nodes}"
    );

    let b = WorkerProc::spawn(&db.url, api.dir.path(), 1, &flags).await;
    let st = api.wait_terminal(&id, Duration::from_secs(120)).await;
    assert_eq!(st["status"], "succeeded", "{st}\n{}", b.log());
    assert_eq!(st["attempts"], 2, "B took the coordination over: {st}");
    assert_eq!(st["node"], b.id.as_str());
    let parts = chunks(&api, &id).await;
    assert_eq!(parts.len(), 2, "24 speeds over 1 slot in chunks of 12");
    let killed = &parts[victim as usize];
    assert_eq!(killed["status"], "done", "{killed}");
    assert_eq!(killed["attempts"], 2, "{killed}");
    assert_eq!(killed["node"], b.id.as_str(), "{killed}");
    for c in &parts {
        assert_eq!(c["status"], "done", "{c}");
    }
    let nodes = api.get_json("/v1/nodes").await;
    let dead = nodes["nodes"]
        .as_array()
        .unwrap()
        .iter()
        .find(|n| n["id"] == a.id.as_str())
        .cloned()
        .unwrap();
    assert_eq!(dead["state"], "lost", "{dead}");
    assert!(dead["chunks"].as_array().unwrap().is_empty());
    assert_eq!(result(&api, &id).await, cli_result(&spec));
}

#[tokio::test]
#[ignore = "needs PostgreSQL; run by .ci/run"]
async fn sqlite_and_postgres_give_the_same_result_for_the_same_spec() {
    let db = Scratch::new().await;
    let specs = [
        json!({"kind": "sensitivity", "model": "mcm", "duration_s": 4,
               "speeds_mph": {"from": 10, "to": 20, "step": 2},
               "parameters": {"k": [35000, 60000], "c_c": [400]},
               "morris": {"ranges": {"k": [30000, 60000], "c_c": [100, 600]}, "trajectories": 2, "seed": 7}}),
        json!({"kind": "monte_carlo", "speed_mph": 17, "realizations": 6, "duration_s": 20,
               "discard_s": 4, "segment_s": 8, "seed": 11}),
        json!({"kind": "optimize", "model": "mcm", "duration_s": 3,
               "speeds_mph": {"from": 12, "to": 18, "step": 2}, "method": "pattern_search",
               "design": {"k": [30000, 60000], "c_c": [100, 800]}, "max_evaluations": 8}),
    ];
    let sqlite = TestServer::spawn_with(Options {
        workers: Some(2),
        extra: vec!["--chunk-size".into(), "5".into()],
        ..Default::default()
    })
    .await;
    let pg = api_node(&db, 1, &["--chunk-size", "3"]).await;
    let _helper = WorkerProc::spawn(&db.url, pg.dir.path(), 1, &["--chunk-size", "3"]).await;
    for spec in &specs {
        let a = sqlite.submit_ok(spec).await;
        let b = pg.submit_ok(spec).await;
        let sa = sqlite.wait_terminal(&a, Duration::from_secs(120)).await;
        let sb = pg.wait_terminal(&b, Duration::from_secs(120)).await;
        assert_eq!(sa["status"], "succeeded", "{sa}");
        assert_eq!(sb["status"], "succeeded", "{sb}");
        let ra = result(&sqlite, &a).await;
        let rb = result(&pg, &b).await;
        assert_eq!(ra.to_string(), rb.to_string(), "{}", spec["kind"]);
        assert_eq!(ra, cli_result(spec), "{}", spec["kind"]);
        assert!(
            chunks(&pg, &b).await.len() > 1,
            "{} was fanned out",
            spec["kind"]
        );
    }
}
