//! Storage faults on real storage, no mocks. The durability contract: a 202 means the
//! study is committed; a storage fault on the submit path is a 503 problem with
//! Retry-After (never a 202, never a 500); the server recovers by itself once the fault
//! is gone, and `/readyz` says not-ready meanwhile. Every test checks the invariant with
//! a [`Ledger`]: every study answered 202 is later readable and reaches a terminal
//! state, and nothing answered 503 is half-stored.
//!
//! - A full disk: SQLite on a small tmpfs mounted for the test (`#[ignore]`d, as it needs
//!   root; `.ci/run` runs it by name, as root on this machine), filled to the last
//!   byte with a filler file, then given room again — no restart.
//! - A database made read-only under the server: PostgreSQL's
//!   `default_transaction_read_only` on the test's scratch database, its sessions
//!   terminated (so the server's connections drop and come back read-only), then
//!   writable again. (On Linux a file system cannot be remounted read-only while a
//!   process holds files open for writing — the kernel answers EBUSY — and root ignores
//!   file modes, so SQLite's read-only error path is covered by the store's unit test,
//!   through SQLite's own `query_only`.)
//! - PostgreSQL restarted under load (`pg_ctlcluster … restart`), in the scale-out
//!   tests; the server is started again at the end even when the test fails.

use std::time::{Duration, Instant};

use rockstudy::service::store::testing;
use serde_json::{json, Value};
use sqlx::Connection;

use crate::helpers::{
    padded_spec, quick_spec, Ledger, Options, Scratch, TestServer, Tmpfs, PG_SERVER,
};

async fn ready(s: &TestServer) -> u16 {
    s.get("/readyz").await.status().as_u16()
}

/// Poll `/readyz` until it answers `want` (within `timeout`).
async fn wait_ready(s: &TestServer, want: u16, timeout: Duration) {
    let deadline = Instant::now() + timeout;
    loop {
        if ready(s).await == want {
            return;
        }
        assert!(
            Instant::now() < deadline,
            "/readyz never answered {want}; log:\n{}",
            s.log()
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "needs root (mounts a tmpfs); run by .ci/run"]
async fn a_full_disk_answers_503_never_loses_an_acknowledged_study_and_recovers_by_itself() {
    let fs = Tmpfs::mount("24m");
    let db = fs.path().join("rockstudy.db").display().to_string();
    let s = TestServer::spawn_with(Options {
        db: Some(db),
        ..Default::default()
    })
    .await;
    let mut ledger = Ledger::default();
    for _ in 0..3 {
        assert_eq!(ledger.submit(&s, &quick_spec()).await, 202);
    }
    let big = padded_spec(800_000);

    fs.fill();
    // Specs of 0.8 MB cannot be stored any more; small ones may still fit in pages the
    // database already has (then they are committed, and answered 202).
    let mut refused = 0;
    for i in 0..12 {
        let spec = if i % 3 == 2 {
            quick_spec()
        } else {
            big.clone()
        };
        if ledger.submit(&s, &spec).await == 503 {
            refused += 1;
        }
    }
    assert!(refused >= 4, "only {refused} refusals on a full disk");
    // Reads of what is stored still work; the node is not ready while writes fail.
    let first = ledger.accepted[0].clone();
    assert_eq!(s.get(&format!("/v1/studies/{first}")).await.status(), 200);
    let r = s.get("/readyz").await;
    assert_eq!(r.status(), 503, "ready on a full disk");
    assert!(r.headers().contains_key("retry-after"));

    // Room again: the server recovers by itself (no restart).
    fs.free();
    wait_ready(&s, 200, Duration::from_secs(15)).await;
    for _ in 0..3 {
        assert_eq!(ledger.submit(&s, &big).await, 202);
        assert_eq!(ledger.submit(&s, &quick_spec()).await, 202);
    }
    ledger.check(&s, Duration::from_secs(60), false).await;
    // Nothing else was stored: every study in the database is one the ledger knows.
    let list = s.get_json("/v1/studies?limit=500").await;
    let stored = list["items"].as_array().unwrap().len();
    assert_eq!(stored, ledger.accepted.len() + ledger.refused.len());
    assert!(
        !s.log().contains("internal error"),
        "a storage fault became a 500"
    );
}

/// Make the scratch database read-only (or writable again) for every new session and
/// end the sessions it has, so the server's connections drop and come back so.
async fn set_read_only(url: &str, on: bool) {
    let name = url.rsplit('/').next().unwrap_or_default().to_string();
    let mut admin = sqlx::PgConnection::connect(&testing::server_url())
        .await
        .expect("admin connection");
    sqlx::query(&format!(
        "ALTER DATABASE {name} SET default_transaction_read_only = {}",
        if on { "on" } else { "off" }
    ))
    .execute(&mut admin)
    .await
    .expect("alter database");
    sqlx::query("SELECT pg_terminate_backend(pid) FROM pg_stat_activity WHERE datname = $1")
        .bind(&name)
        .execute(&mut admin)
        .await
        .expect("terminate sessions");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "needs PostgreSQL; run by .ci/run"]
async fn a_database_made_read_only_under_the_server_answers_503_and_recovers_by_itself() {
    let db = Scratch::new().await;
    let s = TestServer::spawn_with(Options {
        db: Some(db.url.clone()),
        ..Default::default()
    })
    .await;
    let mut ledger = Ledger::default();
    assert_eq!(ledger.submit(&s, &quick_spec()).await, 202);
    set_read_only(&db.url, true).await;
    let mut refused = 0;
    for _ in 0..6 {
        if ledger.submit(&s, &quick_spec()).await == 503 {
            refused += 1;
        }
    }
    assert!(
        refused >= 5,
        "only {refused} of 6 refused on a read-only database"
    );
    wait_ready(&s, 503, Duration::from_secs(10)).await;
    let first = ledger.accepted[0].clone();
    assert_eq!(s.get(&format!("/v1/studies/{first}")).await.status(), 200);
    set_read_only(&db.url, false).await;
    wait_ready(&s, 200, Duration::from_secs(20)).await;
    assert_eq!(ledger.submit(&s, &quick_spec()).await, 202);
    ledger.check(&s, Duration::from_secs(60), true).await;
    assert!(
        !s.log().contains("internal error"),
        "a storage fault became a 500"
    );
}

/// The machine's PostgreSQL cluster (`pg_ctlcluster`), started again on drop.
struct Cluster {
    version: String,
}

impl Cluster {
    fn find() -> Option<Self> {
        let version = std::fs::read_dir("/etc/postgresql")
            .ok()?
            .filter_map(Result::ok)
            .filter_map(|e| e.file_name().into_string().ok())
            .max()?;
        Some(Self { version })
    }

    fn ctl(&self, action: &str) -> bool {
        std::process::Command::new("pg_ctlcluster")
            .args(["--skip-systemctl-redirect", &self.version, "main", action])
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .status()
            .is_ok_and(|s| s.success())
    }
}

impl Drop for Cluster {
    fn drop(&mut self) {
        // Whatever happened, leave the server running for the tests after this one.
        let running = std::process::Command::new("pg_ctlcluster")
            .args([self.version.as_str(), "main", "status"])
            .stdout(std::process::Stdio::null())
            .status()
            .is_ok_and(|s| s.success());
        if !running {
            let _ = self.ctl("start");
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
#[ignore = "needs PostgreSQL (a local cluster, restarted); run by .ci/run"]
async fn postgres_restarted_under_load_loses_no_acknowledged_study() {
    // Exclusive: no other test of this binary talks to PostgreSQL during the restart.
    let _pg = PG_SERVER.write().await;
    let db = Scratch::while_exclusive().await;
    let Some(cluster) = Cluster::find() else {
        panic!("this test restarts the local cluster with pg_ctlcluster, which is missing");
    };
    let s = std::sync::Arc::new(
        TestServer::spawn_with(Options {
            db: Some(db.url.clone()),
            ..Default::default()
        })
        .await,
    );
    // Load: submissions from 4 clients and work running while the server restarts.
    let sweep = json!({"kind":"sweep","model":"mcm","speeds_mph":{"from":10,"to":20,"step":0.5},"duration_s":5});
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let mut clients = Vec::new();
    for c in 0..4 {
        let (s, stop) = (s.clone(), stop.clone());
        let spec: Value = if c % 2 == 0 {
            quick_spec()
        } else {
            sweep.clone()
        };
        clients.push(tokio::spawn(async move {
            let mut ledger = Ledger::default();
            while !stop.load(std::sync::atomic::Ordering::SeqCst) {
                ledger.submit(&s, &spec).await;
                tokio::time::sleep(Duration::from_millis(50)).await;
            }
            ledger
        }));
    }
    tokio::time::sleep(Duration::from_millis(800)).await;
    assert!(cluster.ctl("restart"), "pg_ctlcluster restart failed");
    tokio::time::sleep(Duration::from_millis(1500)).await;
    stop.store(true, std::sync::atomic::Ordering::SeqCst);
    let mut all = Ledger::default();
    for c in clients {
        let l = c.await.expect("client");
        all.accepted.extend(l.accepted);
        all.refused.extend(l.refused);
    }
    eprintln!(
        "during the restart: {} accepted, {} refused (503)",
        all.accepted.len(),
        all.refused.len()
    );
    assert!(all.accepted.len() >= 8, "{} accepted", all.accepted.len());
    wait_ready(&s, 200, Duration::from_secs(30)).await;
    // A commit whose answer was lost with the connection may exist (then complete).
    all.check(&s, Duration::from_secs(120), true).await;
    assert!(
        !s.log().contains("internal error"),
        "a storage fault became a 500:\n{}",
        s.log()
    );
    drop(cluster);
}
