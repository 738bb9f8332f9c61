//! Scale-out figures for BENCHMARKS.md (ignored by default; needs PostgreSQL; run with
//! `cargo test --release --test api scale -- --ignored --nocapture --test-threads 1`).
//!
//! 1. A large transient sweep's wall time with 1, 2 and 4 worker processes (one compute
//!    slot each) against one PostgreSQL database, beside `rockstudy run` of the same spec.
//! 2. The queue overhead per chunk: a sweep of near-empty simulations in chunks of one
//!    simulation, on one worker with one slot, against the same sweep in one process.

use std::time::{Duration, Instant};

use rockstudy::service::store::testing;
use serde_json::{json, Value};

use crate::helpers::{Options, TestServer, WorkerProc};

const REPEATS: usize = 3;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn cli_seconds(spec: &Value) -> f64 {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("spec.json");
    std::fs::write(&path, spec.to_string()).unwrap();
    let t0 = Instant::now();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_rockstudy"))
        .arg("run")
        .arg(&path)
        .output()
        .unwrap();
    assert!(out.status.success());
    t0.elapsed().as_secs_f64()
}

/// Wall time from submission to `succeeded`, polled every 10 ms.
async fn submit_and_time(api: &TestServer, spec: &Value) -> f64 {
    let t0 = Instant::now();
    let id = api.submit_ok(spec).await;
    loop {
        let st = api.study(&id).await;
        match st["status"].as_str() {
            Some("succeeded") => return t0.elapsed().as_secs_f64(),
            Some("failed" | "cancelled") => panic!("{st}"),
            _ => tokio::time::sleep(Duration::from_millis(10)).await,
        }
    }
}

async fn cluster_seconds(spec: &Value, workers: usize, flags: &[&str]) -> Vec<f64> {
    cluster_seconds_env(spec, workers, flags, &[]).await
}

async fn cluster_seconds_env(
    spec: &Value,
    workers: usize,
    flags: &[&str],
    env: &[(&str, &str)],
) -> Vec<f64> {
    let db = testing::scratch_database().await;
    let api = TestServer::spawn_with(Options {
        db: Some(db.clone()),
        workers: Some(0),
        ..Default::default()
    })
    .await;
    let mut procs = Vec::new();
    for _ in 0..workers {
        procs.push(WorkerProc::spawn_env(&db, api.dir.path(), 1, flags, env).await);
    }
    // Let every worker reach its idle poll before the clock starts.
    tokio::time::sleep(Duration::from_millis(500)).await;
    let mut times = Vec::new();
    for _ in 0..REPEATS {
        times.push(submit_and_time(&api, spec).await);
    }
    drop(procs);
    drop(api);
    testing::cleanup(&db).await;
    times
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "scale-out figures; run explicitly"]
async fn scale_out_figures() {
    // 341 SCM runs of 20 s each, chunks of 8 (43 chunks).
    let big = json!({"kind": "sweep", "model": "scm",
        "speeds_mph": {"from": 8, "to": 25, "step": 0.05}, "duration_s": 20});
    let cli: Vec<f64> = (0..REPEATS).map(|_| cli_seconds(&big)).collect();
    println!(
        "large sweep, rockstudy run (one process, rayon on both cores): median {:.2} s of {cli:.2?}",
        median(cli.clone())
    );
    for workers in [1, 2, 4] {
        let t = cluster_seconds(&big, workers, &["--chunk-size", "8"]).await;
        println!(
            "large sweep, {workers} worker process(es) x 1 slot, chunk 8: median {:.2} s of {t:.2?}",
            median(t.clone())
        );
    }
    // One core per worker process, as if each were a one-core machine.
    for workers in [1, 2, 4] {
        let t = cluster_seconds_env(
            &big,
            workers,
            &["--chunk-size", "8"],
            &[("RAYON_NUM_THREADS", "1")],
        )
        .await;
        println!(
            "large sweep, {workers} worker process(es) x 1 slot x 1 rayon thread, chunk 8: median {:.2} s of {t:.2?}",
            median(t.clone())
        );
    }

    // An optimization: one batch per iteration, so per-batch latency adds up.
    let ps: Value =
        serde_json::from_str(include_str!("../../examples/table-6.1-group1-ps.json")).unwrap();
    let cli = median((0..REPEATS).map(|_| cli_seconds(&ps)).collect());
    let one = median(cluster_seconds(&ps, 1, &["--chunk-size", "32"]).await);
    let two = median(
        cluster_seconds_env(
            &ps,
            2,
            &["--chunk-size", "32"],
            &[("RAYON_NUM_THREADS", "1")],
        )
        .await,
    );
    println!(
        "Group-1 pattern search (table-6.1-group1-ps.json): rockstudy run {cli:.2} s; \
         1 worker {one:.2} s; 2 workers x 1 rayon thread {two:.2} s"
    );

    // Near-empty runs (0.05 s of simulated time, ~0.1 ms each), one per chunk.
    let tiny = json!({"kind": "sweep", "model": "mcm",
        "speeds_mph": {"from": 5, "to": 25, "step": 0.1}, "duration_s": 0.05});
    let n = 201.0;
    let cli = median((0..REPEATS).map(|_| cli_seconds(&tiny)).collect());
    let one = median(cluster_seconds(&tiny, 1, &["--chunk-size", "1"]).await);
    let big_chunks = median(cluster_seconds(&tiny, 1, &["--chunk-size", "1000"]).await);
    println!(
        "overhead: {n} chunks of 1 near-empty run on 1 worker: {one:.3} s; one chunk of all: \
         {big_chunks:.3} s; rockstudy run: {cli:.3} s; per chunk: {:.2} ms",
        1e3 * (one - big_chunks) / (n - 1.0)
    );
}
