//! The store's unit tests; most run on both backends (see `on_both_backends!`).

use super::error::{pg_code_is_transient, sqlite_code_is_transient};
use super::*;

mod chunk_queue;
mod labels;
mod study_queue;

use chunk_queue::*;
use labels::*;
use study_queue::*;

/// A store on `backend` (PostgreSQL: a scratch database of the test server, which
/// must answer; those tests are `#[ignore]`d and run by `.ci/run`).
async fn stores(backend: Backend) -> Vec<(Store, Box<dyn std::any::Any>, Option<String>)> {
    match backend {
        Backend::Sqlite => {
            let dir = tempfile::tempdir().unwrap();
            let path = dir.path().join("with space?#.db").display().to_string();
            vec![(Store::connect(&path).await.unwrap(), Box::new(dir), None)]
        }
        Backend::Postgres => {
            let url = testing::scratch_database().await;
            vec![(Store::connect(&url).await.unwrap(), Box::new(()), Some(url))]
        }
    }
}

/// Each listed test (an `async fn(Backend)` of this module) as a test on SQLite, in
/// `sqlite::`, and one on PostgreSQL, in `postgres::`: ignored by a plain `cargo test`
/// (a missing server must not pass as a skipped test), run by `.ci/run` with
/// `cargo test --release --lib -- --ignored service::store::tests::postgres::`.
macro_rules! on_both_backends {
    ($($name:ident),* $(,)?) => {
        mod sqlite {
            $(
                #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
                async fn $name() {
                    super::$name(super::Backend::Sqlite).await
                }
            )*
        }
        mod postgres {
            $(
                #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
                #[ignore = "needs PostgreSQL; run by .ci/run"]
                async fn $name() {
                    super::$name(super::Backend::Postgres).await
                }
            )*
        }
    };
}

on_both_backends!(
    the_queue_limit_holds_for_concurrent_submissions_from_many_nodes,
    concurrent_claims_never_hand_out_a_study_twice,
    recovery_requeues_running_studies_and_fails_those_out_of_attempts,
    an_expired_lease_is_taken_over_and_the_old_claim_is_fenced_off,
    a_cancel_whose_coordinator_died_ends_the_study_when_the_lease_expires,
    chunks_are_served_in_fair_virtual_time_across_studies,
    chunks_are_claimed_once_renewed_fenced_and_reused,
    nodes_register_heartbeat_and_show_their_work,
    idempotency_keys_and_the_queue_limit,
    the_result_and_the_state_are_written_together,
    the_quick_lane_claims_only_quick_work_and_a_demoted_one_leaves_it,
    retention_deletes_ended_studies_by_age_then_by_bytes_oldest_first,
    labels_filter_and_ids_are_found_by_prefix,
);

async fn done(v: Vec<(Store, Box<dyn std::any::Any>, Option<String>)>) {
    for (s, _, url) in v {
        s.close().await;
        if let Some(u) = url {
            testing::cleanup(&u).await;
        }
    }
}

fn new(key: Option<&str>) -> NewStudy {
    NewStudy {
        kind: "simulate".into(),
        spec: serde_json::json!({"kind":"simulate","speed_mph":15}),
        total: 1,
        idempotency_key: key.map(str::to_string),
        quick: false,
        meta: Default::default(),
    }
}

fn lease() -> i64 {
    now_ms() + 30_000
}

fn c(node: &str, attempt: i64) -> Claim<'_> {
    Claim { node, attempt }
}

/// A real SQLite fault, not a mock: the writer connection limited to a few more pages
/// (`max_page_count`, per connection) runs out of room like a full disk.
#[tokio::test]
async fn a_full_database_is_a_transient_error_and_never_an_acknowledged_loss() {
    let dir = tempfile::tempdir().unwrap();
    let s = Store::connect(&dir.path().join("f.db").display().to_string())
        .await
        .unwrap();
    let Pools::Sqlite { writer, .. } = &s.pools else {
        panic!()
    };
    let (pages,): (i64,) = sqlx::query_as("PRAGMA page_count")
        .fetch_one(writer)
        .await
        .unwrap();
    sqlx::query(&format!("PRAGMA max_page_count = {}", pages + 8))
        .execute(writer)
        .await
        .unwrap();
    let big = |n: usize| NewStudy {
        spec: serde_json::json!({"kind":"simulate","pad":"x".repeat(n)}),
        ..new(None)
    };
    let mut full = None;
    for _ in 0..20 {
        match s.insert(big(20_000), 1000).await {
            Ok(_) => {}
            Err(e) => {
                full = Some(e);
                break;
            }
        }
    }
    let e = full.expect("the limited database filled up");
    assert!(e.is_transient(), "{e}");
    assert!(e.to_string().contains("full"), "{e}");
    // Whatever comes next is either committed (and readable by everyone) or an
    // error: never acknowledged and lost.
    for _ in 0..5 {
        if let Ok(Inserted::Created(row)) = s.insert(new(None), 1000).await {
            assert!(
                s.get(&row.id).await.unwrap().is_some(),
                "acknowledged, not stored"
            );
        }
    }
    // A read-only database is transient too (it may be remounted), a constraint
    // violation is not.
    sqlx::query("PRAGMA query_only = ON")
        .execute(writer)
        .await
        .unwrap();
    let ro = s.insert(new(None), 1000).await.unwrap_err();
    assert!(ro.is_transient(), "{ro}");
    sqlx::query("PRAGMA query_only = OFF")
        .execute(writer)
        .await
        .unwrap();
    let Inserted::Created(row) = s.insert(new(None), 1000).await.unwrap() else {
        panic!()
    };
    let dup = writer!(s, |db| sqlx::query(
        "INSERT INTO studies (id, kind, status, spec, progress_total, created_at) \
         VALUES ($1, 'simulate', 'queued', '{}', 1, 'now')"
    )
    .bind(&row.id)
    .execute(db)
    .await
    .map(|_| ()));
    let dup = StoreError::Db(dup.unwrap_err());
    assert!(!dup.is_transient(), "{dup}");
    assert!(!StoreError::Corrupt("x".into()).is_transient());
    s.close().await;
}

#[test]
fn statuses_are_named_as_serde_names_them_and_parse_back() {
    for s in Status::ALL {
        let serde = serde_json::to_value(s).unwrap();
        assert_eq!(serde.as_str(), Some(s.as_str()));
        assert_eq!(s.to_string(), s.as_str());
        assert_eq!(s.as_str().parse::<Status>(), Ok(*s));
    }
    assert_eq!(
        Status::ALL.iter().map(|s| s.as_str()).collect::<Vec<_>>(),
        ["queued", "running", "succeeded", "failed", "cancelled"]
    );
    assert_eq!(
        "done".parse::<Status>(),
        Err("unknown status `done`; one of queued, running, succeeded, failed, cancelled".into())
    );
    let chunk: Vec<&str> = <ChunkStatus as strum::VariantArray>::VARIANTS
        .iter()
        .map(|s| s.as_str())
        .collect();
    assert_eq!(chunk, ["queued", "running", "done", "failed", "cancelled"]);
}

#[test]
fn postgres_connection_and_resource_errors_are_transient() {
    for c in [
        "08006", "08001", "57P01", "57P03", "53100", "53300", "40001", "58030",
    ] {
        assert!(pg_code_is_transient(c), "{c}");
    }
    for c in ["23505", "42P01", "22P02", "XX001"] {
        assert!(!pg_code_is_transient(c), "{c}");
    }
    // SQLITE_IOERR_WRITE (778) and SQLITE_BUSY_SNAPSHOT (517) by their primary code.
    assert!(sqlite_code_is_transient(778) && sqlite_code_is_transient(517));
    assert!(!sqlite_code_is_transient(19) && !sqlite_code_is_transient(11));
}
