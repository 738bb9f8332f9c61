//! Tests of the study queue: submissions, claims, leases, fencing, cancel, results,
//! the quick lane and retention.

use super::*;

pub(super) async fn concurrent_claims_never_hand_out_a_study_twice(backend: Backend) {
    let all_stores = stores(backend).await;
    for (s, ..) in &all_stores {
        for _ in 0..50 {
            assert!(matches!(
                s.insert(new(None), 1000).await.unwrap(),
                Inserted::Created(_)
            ));
        }
        let mut tasks = Vec::new();
        for n in 0..8 {
            let s = s.clone();
            tasks.push(tokio::spawn(async move {
                let mut got = Vec::new();
                while let Some(r) = s
                    .claim_study(&format!("n{n}"), lease(), 3, Lane::Normal)
                    .await
                    .unwrap()
                {
                    got.push(r.id);
                }
                got
            }));
        }
        let mut all = Vec::new();
        for t in tasks {
            all.extend(t.await.unwrap());
        }
        let n = all.len();
        all.sort();
        all.dedup();
        assert_eq!((n, all.len()), (50, 50), "{:?}", s.backend());
    }
    done(all_stores).await;
}

pub(super) async fn recovery_requeues_running_studies_and_fails_those_out_of_attempts(
    backend: Backend,
) {
    let all = stores(backend).await;
    for (s, ..) in &all {
        s.insert(new(None), 10).await.unwrap();
        s.insert(new(None), 10).await.unwrap();
        let a = s
            .claim_study("n", lease(), 3, Lane::Normal)
            .await
            .unwrap()
            .unwrap();
        assert_eq!(s.recover(3).await.unwrap(), (1, 0));
        let a2 = s
            .claim_study("n", lease(), 3, Lane::Normal)
            .await
            .unwrap()
            .unwrap();
        assert_eq!((a2.id.as_str(), a2.attempts), (a.id.as_str(), 2));
        assert_eq!(s.recover(2).await.unwrap(), (0, 1));
        let row = s.get(&a.id).await.unwrap().unwrap();
        assert_eq!(row.status, Status::Failed);
        assert!(row.error.unwrap().contains("gave up after 2 attempts"));
    }
    done(all).await;
}

/// A study's stored best so far.
async fn best(s: &Store, id: &str) -> Option<String> {
    s.get(id).await.unwrap().unwrap().progress_best
}

pub(super) async fn an_expired_lease_is_taken_over_and_the_old_claim_is_fenced_off(
    backend: Backend,
) {
    let all = stores(backend).await;
    for (s, ..) in &all {
        s.insert(new(None), 10).await.unwrap();
        let a = s
            .claim_study("old", now_ms() - 1, 3, Lane::Normal)
            .await
            .unwrap()
            .unwrap();
        let b = s
            .claim_study("new", lease(), 3, Lane::Normal)
            .await
            .unwrap()
            .unwrap();
        assert_eq!((a.id.as_str(), b.attempts), (b.id.as_str(), 2));
        assert_eq!(b.node_id.as_deref(), Some("new"));
        let old = c("old", a.attempts);
        assert_eq!(
            s.renew_study(&a.id, old, lease(), 1, 1, Some("{\"evaluations\":99}"))
                .await
                .unwrap(),
            Liveness::Stop
        );
        let result = Outcome::Succeeded {
            result: "{}".into(),
        };
        assert!(s.finish(&a.id, old, &result).await.unwrap().is_none());
        // The old claim cannot plan either.
        let plan = [NewChunk {
            idx: 0,
            tasks: "[]".into(),
            simulations: 1,
        }];
        assert!(matches!(
            s.ensure_batch(&a.id, old, 0, "d", &plan, false).await,
            Err(StoreError::Fenced(_))
        ));
        let new_claim = c("new", b.attempts);
        assert_eq!(
            s.renew_study(&a.id, new_claim, lease(), 1, 1, Some("{\"evaluations\":1}"))
                .await
                .unwrap(),
            Liveness::Continue
        );
        // The best so far is written by the live claim only and kept by a renewal
        // without one.
        assert_eq!(best(s, &a.id).await.as_deref(), Some("{\"evaluations\":1}"));
        s.renew_study(&a.id, new_claim, lease(), 1, 1, None)
            .await
            .unwrap();
        assert_eq!(best(s, &a.id).await.as_deref(), Some("{\"evaluations\":1}"));
        assert!(s.finish(&a.id, new_claim, &result).await.unwrap().is_some());

        // The same node claiming again after its own lease lapsed: the older claim
        // of that node is fenced off too.
        s.insert(new(None), 10).await.unwrap();
        let first = s
            .claim_study("n", now_ms() - 1, 3, Lane::Normal)
            .await
            .unwrap()
            .unwrap();
        // A best so far written under the first claim (its lease still lapsed) …
        s.renew_study(
            &first.id,
            c("n", first.attempts),
            now_ms() - 1,
            0,
            1,
            Some("{}"),
        )
        .await
        .unwrap();
        assert_eq!(best(s, &first.id).await.as_deref(), Some("{}"));
        let second = s
            .claim_study("n", lease(), 3, Lane::Normal)
            .await
            .unwrap()
            .unwrap();
        assert_eq!(first.id, second.id);
        // … is cleared when the run starts again.
        assert_eq!(second.progress_best, None);
        assert_eq!(
            s.renew_study(&first.id, c("n", first.attempts), lease(), 0, 1, None)
                .await
                .unwrap(),
            Liveness::Stop
        );
        assert!(!s
            .requeue_interrupted(&first.id, c("n", first.attempts), false)
            .await
            .unwrap());
        assert!(s
            .requeue_interrupted(&first.id, c("n", second.attempts), false)
            .await
            .unwrap());

        // Out of attempts: an expired lease is not taken over but failed.
        s.insert(new(None), 10).await.unwrap();
        let x = s
            .claim_study("x", now_ms() - 1, 1, Lane::Normal)
            .await
            .unwrap();
        let x = match x {
            Some(r) if r.attempts == 1 => r,
            // The requeued study above came first; take the next one.
            _ => s
                .claim_study("x", now_ms() - 1, 1, Lane::Normal)
                .await
                .unwrap()
                .unwrap(),
        };
        assert!(s
            .claim_study("y", lease(), 1, Lane::Normal)
            .await
            .unwrap()
            .is_none_or(|r| r.id != x.id));
        let ended = s.reap_expired(1).await.unwrap();
        let failed = ended.iter().find(|r| r.id == x.id).unwrap();
        assert_eq!(failed.status, Status::Failed);
        assert!(failed.error.as_deref().unwrap().contains("node x stopped"));
    }
    done(all).await;
}

pub(super) async fn a_cancel_whose_coordinator_died_ends_the_study_when_the_lease_expires(
    backend: Backend,
) {
    let all = stores(backend).await;
    for (s, ..) in &all {
        s.insert(new(None), 10).await.unwrap();
        let a = s
            .claim_study("dead", now_ms() - 1, 3, Lane::Normal)
            .await
            .unwrap()
            .unwrap();
        let plan = [NewChunk {
            idx: 0,
            tasks: "[1]".into(),
            simulations: 1,
        }];
        s.ensure_batch(&a.id, c("dead", a.attempts), 0, "d", &plan, false)
            .await
            .unwrap();
        s.request_cancel(&a.id).await.unwrap();
        // Not taken over (it is to be cancelled), but ended by the reaper.
        assert!(s
            .claim_study("other", lease(), 3, Lane::Normal)
            .await
            .unwrap()
            .is_none());
        let ended = s.reap_expired(3).await.unwrap();
        assert_eq!(ended.len(), 1);
        assert_eq!(ended[0].status, Status::Cancelled);
        let chunks = s.chunks_of(&a.id).await.unwrap();
        assert_eq!(chunks[0].status, ChunkStatus::Cancelled);
        assert!(s
            .claim_chunk("w", lease(), 3, Lane::Normal)
            .await
            .unwrap()
            .is_none());
    }
    done(all).await;
}

/// Defect: the limit was a COUNT and then an INSERT, so API nodes submitting at the
/// same moment each saw room and together overfilled the queue.
pub(super) async fn the_queue_limit_holds_for_concurrent_submissions_from_many_nodes(
    backend: Backend,
) {
    const LIMIT: u64 = 5;
    let all = stores(backend).await;
    for (s, _, url) in &all {
        // Four API nodes (PostgreSQL: four pools on the one database).
        let mut nodes = vec![s.clone()];
        if let Some(url) = url {
            for _ in 0..3 {
                nodes.push(Store::connect(url).await.unwrap());
            }
        }
        let tasks: Vec<_> = (0..48)
            .map(|i| {
                let node = nodes[i % nodes.len()].clone();
                tokio::spawn(async move { node.insert(new(None), LIMIT).await })
            })
            .collect();
        let mut created = 0;
        for t in tasks {
            match t.await.unwrap().unwrap() {
                Inserted::Created(_) => created += 1,
                Inserted::QueueFull => {}
                Inserted::Existing(row) => panic!("no key, yet existing: {row:?}"),
            }
        }
        assert_eq!(created, LIMIT, "studies accepted");
        assert_eq!(s.counts().await.unwrap()[&Status::Queued], LIMIT as i64);
        for n in nodes.iter().skip(1) {
            n.close().await;
        }
    }
    done(all).await;
}

pub(super) async fn idempotency_keys_and_the_queue_limit(backend: Backend) {
    let all = stores(backend).await;
    for (s, ..) in &all {
        let Inserted::Created(a) = s.insert(new(Some("k")), 2).await.unwrap() else {
            panic!()
        };
        let Inserted::Existing(b) = s.insert(new(Some("k")), 2).await.unwrap() else {
            panic!()
        };
        assert_eq!(a.id, b.id);
        s.insert(new(None), 2).await.unwrap();
        assert!(matches!(
            s.insert(new(None), 2).await.unwrap(),
            Inserted::QueueFull
        ));
    }
    done(all).await;
}

pub(super) async fn the_result_and_the_state_are_written_together(backend: Backend) {
    let all = stores(backend).await;
    for (s, ..) in &all {
        s.insert(new(None), 10).await.unwrap();
        let r = s
            .claim_study("n", lease(), 3, Lane::Normal)
            .await
            .unwrap()
            .unwrap();
        let done = s
            .finish(
                &r.id,
                c("n", r.attempts),
                &Outcome::Succeeded {
                    result: "{\"kind\":\"simulate\"}".into(),
                },
            )
            .await
            .unwrap()
            .unwrap();
        assert_eq!(done.status, Status::Succeeded);
        assert_eq!(done.progress_done, done.progress_total);
        assert!(s.result(&r.id).await.unwrap().is_some());
        // A second finish (the study is no longer running) changes nothing.
        assert!(s
            .finish(&r.id, c("n", r.attempts), &Outcome::Cancelled)
            .await
            .unwrap()
            .is_none());
        assert!(s.delete(&r.id).await.unwrap());
        assert!(s.result(&r.id).await.unwrap().is_none());
        let filter = ListFilter {
            status: Some(Status::Queued),
            kind: Some("simulate".into()),
            before_seq: Some(1_000_000),
            limit: 10,
            ..Default::default()
        };
        assert!(s.list(&filter).await.unwrap().is_empty());
    }
    done(all).await;
}
pub(super) async fn the_quick_lane_claims_only_quick_work_and_a_demoted_one_leaves_it(
    backend: Backend,
) {
    let all = stores(backend).await;
    for (s, ..) in &all {
        let quick = |q: bool| NewStudy {
            quick: q,
            ..new(None)
        };
        s.insert(quick(false), 10).await.unwrap();
        s.insert(quick(true), 10).await.unwrap();
        let q = s
            .claim_study("n", lease(), 3, Lane::Quick)
            .await
            .unwrap()
            .unwrap();
        assert!(q.quick);
        assert!(s
            .claim_study("n", lease(), 3, Lane::Quick)
            .await
            .unwrap()
            .is_none());
        // Chunks of a quick study are quick when small enough.
        let plan: Vec<NewChunk> = [1, QUICK_MAX_SIMULATIONS + 1]
            .iter()
            .enumerate()
            .map(|(i, &n)| NewChunk {
                idx: i as i64,
                tasks: format!("[{i}]"),
                simulations: n,
            })
            .collect();
        let claim = c("n", q.attempts);
        s.ensure_batch(&q.id, claim, 0, "d", &plan, true)
            .await
            .unwrap();
        assert_eq!(s.batch_state(&q.id, 0).await.unwrap().slow, 1);
        let ch = s
            .claim_chunk("w", lease(), 3, Lane::Quick)
            .await
            .unwrap()
            .unwrap();
        assert_eq!(ch.idx, 0);
        assert!(s
            .claim_chunk("w", lease(), 3, Lane::Quick)
            .await
            .unwrap()
            .is_none());
        // Demoted: back to the queue, attempt not counted, for the normal lane only.
        assert!(s
            .requeue_chunk(ch.seq, c("w", ch.attempts), true)
            .await
            .unwrap());
        assert!(s
            .claim_chunk("w", lease(), 3, Lane::Quick)
            .await
            .unwrap()
            .is_none());
        assert_eq!(s.batch_state(&q.id, 0).await.unwrap().slow, 2);
        let again = s
            .claim_chunk("w", lease(), 3, Lane::Normal)
            .await
            .unwrap()
            .unwrap();
        assert_eq!((again.seq, again.attempts), (ch.seq, 1));
        assert!(s.requeue_interrupted(&q.id, claim, true).await.unwrap());
        assert!(s
            .claim_study("n", lease(), 3, Lane::Quick)
            .await
            .unwrap()
            .is_none());
        let row = s.get(&q.id).await.unwrap().unwrap();
        assert!(!row.quick && row.attempts == 0);
        assert!(row.stored_bytes > 0);
    }
    done(all).await;
}

pub(super) async fn retention_deletes_ended_studies_by_age_then_by_bytes_oldest_first(
    backend: Backend,
) {
    let all = stores(backend).await;
    for (s, ..) in &all {
        let mut ended = Vec::new();
        for _ in 0..4 {
            let Inserted::Created(_) = s.insert(new(None), 100).await.unwrap() else {
                panic!()
            };
            let r = s
                .claim_study("n", lease(), 3, Lane::Normal)
                .await
                .unwrap()
                .unwrap();
            let result = Outcome::Succeeded {
                result: format!("{{\"pad\":\"{}\"}}", "y".repeat(1000)),
            };
            let done = s.finish(&r.id, c("n", r.attempts), &result).await.unwrap();
            assert!(done.unwrap().stored_bytes > 1000);
            ended.push(r.id);
        }
        let Inserted::Created(waiting) = s.insert(new(None), 100).await.unwrap() else {
            panic!()
        };
        // The first two ended long ago.
        for id in &ended[..2] {
            writer!(s, |db| sqlx::query(
                "UPDATE studies SET finished_at = '2020-01-01T00:00:00.000Z' WHERE id = $1"
            )
            .bind(id)
            .execute(db)
            .await
            .unwrap()
            .rows_affected());
        }
        let before = s.stored_bytes().await.unwrap();
        let r = s
            .apply_retention(Some("2021-01-01T00:00:00.000Z"), None, None)
            .await
            .unwrap();
        assert_eq!((r.by_age, r.by_bytes), (2, 0));
        assert_eq!(r.stored_bytes, before - r.bytes_freed);
        assert!(s.get(&ended[0]).await.unwrap().is_none());
        assert!(s.result(&ended[1]).await.unwrap().is_none());
        // Over the byte limit: the oldest ended study goes; the queued one stays
        // even when the limit cannot be met.
        let r = s
            .apply_retention(None, Some(r.stored_bytes - 1), None)
            .await
            .unwrap();
        assert_eq!(r.by_bytes, 1);
        assert!(s.get(&ended[2]).await.unwrap().is_none());
        assert!(s.get(&ended[3]).await.unwrap().is_some());
        let r = s.apply_retention(None, Some(1), None).await.unwrap();
        assert_eq!(r.by_bytes, 1);
        assert!(s.get(&waiting.id).await.unwrap().is_some());
        assert_eq!(s.stored_bytes().await.unwrap(), r.stored_bytes);
    }
    done(all).await;
}
